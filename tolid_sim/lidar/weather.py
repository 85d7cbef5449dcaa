"""Adverse-condition physics of LiDAR echoes: fog, falling snow and a wet road, as per-beam inputs of the
sweep kernel (:func:`.kernels.sweep_returns`), computed in numpy once per parameter set or per sweep.

Units are the kernel's: a candidate echo's received power is relative to a white Lambertian target
(ρ = 1) at normal incidence, ``(ρ + g)·|cos θ|·exp(−2a·d)/d²`` (:func:`.realism.received_power`), a the
sensor's clear-air attenuation (1/m). Parameters come from the condition registry
(:mod:`tolid_sim.conditions.registry`, each cited there); the constants below cite their own sources.

- **Fog** (Hahner et al., "Fog Simulation on Real LiDAR Point Clouds for 3D Object Detection in Adverse
  Weather", ICCV 2021; Robo3D ``create/kitti_c/fog/fog_simulation.py``,
  ``generate_integral_lookup_table.py``).
  Hard targets: every echo's power is multiplied by exp(−2α·d) (two-way extinction at the fog's α). Soft
  target: the fog itself returns, along the beam up to its hard hit R0,
  P_soft(R) = π·β·∫ s(2(R − R')/c)·ξ(R')·exp(−2(a + α)R')/R'² dR' (Hahner's eq. for the soft-target impulse
  response, in the relative units above: a Lambertian hard target's differential reflectivity is
  β0 = ρ/π, so β enters as π·β), s the transmitted pulse normalised to peak 1,
  s(t) = sin²(π·t / (2·τ_h)) on [0, 2·τ_h] (τ_h the half-power width), ξ the receiver overlap (0 below
  ``overlap_start_m``, linear to 1 at ``overlap_full_m``). The sensor sees the peak of P_soft: one echo at
  its range R_peak with its power, tabulated over R0 (:func:`fog_table`). It is an echo like any other:
  ranked by power, range-gated, dropped by the SNR model, and its intensity is that of a white
  Lambertian target at normal incidence at R_peak returning the same power: it reads as reflectivity
  ρ_eff = P_peak·R_peak²·exp(2a·R_peak) (``calibrated``: 100·ρ_eff, ~3.6 of 100 in heavy fog, ~0.7 in
  light; ``physical``: P_peak·R_peak²; ``carla``: exp(−a·R_peak)).
- **Snow** (Hahner et al., "LiDAR Snowfall Simulation for Robust 3D Object Detection", CVPR 2022; Robo3D
  ``create/kitti_c/snow/sampling.py``, ``simulation.py``). The snowfall rate S (mm/h water equivalent) and
  terminal velocity v give the volume share of snow, φ = S / (3.6e6 · ρ_s · v) (ρ_s = 0.1 g/cm³,
  ``compute_occupancy``), and the rain-equivalent rate R_r = (S / (487 · ρ_s · D_0 · v))^1.5
  (D_0 = 3 mm, ``snowfall_rate_to_rainfall_rate``) sets the Gunn-Marshall (1958) exponential size
  distribution N(D) ∝ exp(−Λ·D), Λ = 25.5 · R_r^−0.48 /cm (``gunn_marshall``). The flakes' number density
  is n = φ / <π D³/6> = φ·Λ³/π. Along a beam of full divergence θ the footprint has radius w(r) = r·θ/2,
  so flakes are a Poisson process of rate n·π·w(r)² per metre (:func:`flake_draw`; the kernel walks a
  beam's flakes up to its nearest hit with :func:`flake_step`); a flake of diameter D
  occludes the share s = min(1, (D/2)² / w(r)²) of the beam, returns an echo of power
  s·ρ_snow·ξ(r)·exp(−2a·r)/r² (times the share left by nearer flakes) and leaves 1 − s for what lies
  behind it.
- **Wet road** (Hahner et al., CVPR 2022, wet-ground model; Robo3D ``create/kitti_c/wet_ground``). A water
  film of height h on a pavement of texture depth d covers the share f = clip(h / d, 0, 1) of the road;
  the covered part reflects R(θ) specularly (unpolarised Fresnel reflectance air → water,
  :func:`fresnel_reflectance`) and the diffuse echo is ρ·|cos θ|·[(1 − f) + f·(1 − R(θ))²] (in and out
  through the film); the specular share f·R(θ) mirrors the beam onto whatever it meets next, whose echo
  returns the same way (power (f·R)²·(ρ + g)·|cos θ_obj|·exp(−2a(d1 + d2))/(d1 + d2)²) and is measured
  at range d1 + d2 along the original beam: a ghost below the road, the mirror image of the object.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ..classes import SIM_INDEX
from ..errors import UserError
from .jit import njit

SPEED_OF_LIGHT = 299_792_458.0
"""m/s (exact, SI)."""
AIR_REFRACTIVE_INDEX = 1.0003
"""Of air (Robo3D ``create/kitti_c/wet_ground/phy_equations.py``, ``nair`` default)."""
SNOW_REFLECTIVITY = 0.9
"""Diffuse reflectivity of a snowflake at 905 nm: fresh snow's albedo near 0.9 µm is ~0.9 (Warren,
"Optical properties of snow", Rev. Geophys. 20(1), 1982, Fig. 9; approx.)."""
SNOW_DENSITY_G_CM3 = 0.1
"""Density of a snowflake (Robo3D ``snow/sampling.py``, ``compute_occupancy`` default, 0.01-0.2)."""
SNOWFLAKE_DIAMETER_M = 0.003
"""Reference flake diameter of the snowfall -> rain-rate conversion (``snowfall_rate_to_rainfall_rate``)."""
ROBO3D_BEAM_DIVERGENCE_RAD = 0.003
"""Full beam divergence used when the spec gives none (Robo3D ``snow/simulation.py``, beam_divergence)."""
SNOW_OVERLAP_START_M, SNOW_OVERLAP_FULL_M = 0.9, 1.0
"""Receiver overlap for flake echoes: Hahner's ParameterSet defaults r_1 / r_2 (``fog_simulation.py``)."""
FLAKES_PER_BEAM = 8
"""The nearest this many flakes of each beam are sampled (for a 3 mrad beam as far as ~14 m in light,
~29 m in heavy snow, the registry's severities); a flake there occludes on average ~4e-4 (light) to
~1.2e-3 (heavy) of the footprint and echoes ~1.5e-6 of a white target at 1 m, 30 times below the
presets' SNR thresholds (semantickitti 3.96e-5), so farther flakes enter only by their mean
transmission (:func:`snow_tail_extinction`)."""
GROUND_CLASSES = ("road", "lane_marking", "parking", "sidewalk", "curb", "other_ground")
"""Sim classes a water film covers (``wet_ground``)."""
FOG_TABLE_STEP_M = 0.01
"""Range step (m) of the fog tables and of their integration grid."""


# ----------------------------------------------------------------------------------------------- fog


class FogTable(NamedTuple):
    """The soft-target echo of a beam whose hard hit is at R0 = i·``step`` (m): its range ``r_peak (T,)``
    and power ``p_peak (T,)``; R0 beyond the table take the last entry (the peak lies nearer)."""

    step: float
    r_peak: np.ndarray
    p_peak: np.ndarray


def pulse(t: np.ndarray, tau_h: float) -> np.ndarray:
    """The transmitted pulse normalised to peak 1: sin²(π·t / (2·τ_h)) on [0, 2·τ_h], 0 elsewhere (Hahner
    ICCV 2021, eq. for P_T(t); τ_h in seconds is its half-power width)."""
    t = np.asarray(t, dtype=np.float64)
    return np.where((t >= 0) & (t <= 2 * tau_h), np.sin(np.pi * t / (2 * tau_h)) ** 2, 0.0)


def overlap(r: np.ndarray, start: float, full: float) -> np.ndarray:
    """Receiver overlap ξ(r): 0 below ``start`` m, linear to 1 at ``full`` m, 1 beyond (Hahner's
    ``linear_xsi``)."""
    r = np.asarray(r, dtype=np.float64)
    if full <= start:
        return (r >= start).astype(np.float64)
    return np.clip((r - start) / (full - start), 0.0, 1.0)


def _fog_args(params: dict[str, float]) -> tuple[float, float, float, float, float]:
    try:
        out = tuple(
            float(params[k])
            for k in (
                "extinction_per_m",
                "backscatter_per_m_sr",
                "pulse_half_power_ns",
                "overlap_start_m",
                "overlap_full_m",
            )
        )
    except KeyError as e:
        raise UserError(
            f"condition fog: parameter {e.args[0]!r} missing; use the registry's fog params"
        ) from None
    return out  # type: ignore[return-value]


def fog_table(params: dict[str, float], attenuation: float) -> FogTable:
    """The :class:`FogTable` of fog ``params`` (registry keys ``extinction_per_m``, ``backscatter_per_m_sr``,
    ``pulse_half_power_ns``, ``overlap_start_m``, ``overlap_full_m``) for a sensor of clear-air
    ``attenuation`` (1/m), cached per parameter set."""
    return _fog_table(*_fog_args(params), float(attenuation))


@lru_cache(maxsize=32)
def _fog_table(
    alpha: float, beta: float, tau_ns: float, r1: float, r2: float, attenuation: float
) -> FogTable:
    """P_soft(R; R0) on a grid of R and R0 (step :data:`FOG_TABLE_STEP_M`, midpoint rule in R'):
    with K[j, k] = s(2(R_j − R'_k)/c)·ξ(R'_k)·exp(−2(a + α)R'_k)/R'_k²·dr,
    P(R_j; R0_i) = π·β·Σ_{k < min(i, j)} K[j, k] (the integral stops at the hard hit), a cumulative sum
    along k; its peak over j for each i. The grid
    reaches far enough past the overlap for the peak of the untruncated P to lie inside it; from that R0
    on the table is constant."""
    tau = tau_ns * 1e-9
    span = SPEED_OF_LIGHT * tau  # the pulse's extent in range: 2·τ_h·c/2
    dr = FOG_TABLE_STEP_M
    r_end = r2 + 2.0 * span + 1.0
    n = int(math.ceil(r_end / dr)) + 1
    r = np.arange(n) * dr  # R (and R0) grid
    rp = r + 0.5 * dr  # R' midpoints of the cells [r_k, r_k + dr)
    g = overlap(rp, r1, r2) * np.exp(-2.0 * (attenuation + alpha) * rp) / (rp * rp) * dr
    lag = r[:, None] - rp[None, :]  # R − R'
    K = pulse(2.0 * lag / SPEED_OF_LIGHT, tau) * g[None, :]
    C = np.cumsum(K, axis=1)  # C[j, i] = sum over R' cells below r_{i+1}
    # P(R_j; R0_i): R' up to min(R_j, R0_i); cells wholly below R0_i are k < i.
    idx = np.minimum(np.arange(n)[None, :], np.arange(n)[:, None])  # [i, j] -> min(i, j)
    Cpad = np.concatenate([np.zeros((n, 1)), C], axis=1)  # Cpad[j, m] = sum of the first m cells
    P = math.pi * beta * Cpad[np.arange(n)[None, :], idx]  # (i over R0, j over R)
    j_peak = np.argmax(P, axis=1)
    p_peak = P[np.arange(n), j_peak]
    r_peak = r[j_peak]
    full_peak = int(j_peak[-1])
    if full_peak >= n - int(span / dr) - 1:  # pragma: no cover - the grid above is wide enough
        raise RuntimeError("fog table: the soft-target peak lies beyond the integration grid")
    for a in (r_peak, p_peak):
        a.setflags(write=False)
    return FogTable(dr, r_peak.astype(np.float64), p_peak.astype(np.float64))


def soft_target_power(
    R: float, R0: float, params: dict[str, float], attenuation: float, n: int = 20001
) -> float:
    """P_soft(R) of a beam whose hard hit is at ``R0`` (m) by direct quadrature (Simpson on ``n`` points
    over the pulse's window), for checking :func:`fog_table`."""
    alpha, beta, tau_ns, r1, r2 = _fog_args(params)
    tau = tau_ns * 1e-9
    lo, hi = max(R - SPEED_OF_LIGHT * tau, r1), min(R, R0)
    if hi <= lo:
        return 0.0
    x = np.linspace(lo, hi, n)
    y = pulse(2.0 * (R - x) / SPEED_OF_LIGHT, tau) * overlap(x, r1, r2)
    y = y * np.exp(-2.0 * (attenuation + alpha) * x) / (x * x)
    h = (hi - lo) / (n - 1)
    return float(math.pi * beta * h / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum()))


# ---------------------------------------------------------------------------------------------- snow


def snow_number_density(params: dict[str, float]) -> tuple[float, float]:
    """(n flakes per m³, Λ the Gunn-Marshall rate parameter in 1/m) of snow ``params``
    (``snowfall_rate_mm_h``, ``terminal_velocity_m_s``; module docstring for the formulas)."""
    try:
        s, v = float(params["snowfall_rate_mm_h"]), float(params["terminal_velocity_m_s"])
    except KeyError as e:
        raise UserError(
            f"condition snow: parameter {e.args[0]!r} missing; use the registry's snow params"
        ) from None
    if not (s > 0 and v > 0):
        raise UserError(f"condition snow: snowfall_rate_mm_h {s} and terminal_velocity_m_s {v} must be > 0")
    phi = s / (3.6e6 * SNOW_DENSITY_G_CM3 * v)  # water density 1 g/cm³
    rain = (s / (487.0 * SNOW_DENSITY_G_CM3 * SNOWFLAKE_DIAMETER_M * v)) ** 1.5
    lam = 25.5 * rain**-0.48 * 100.0  # 1/cm -> 1/m
    return phi * lam**3 / math.pi, lam


def footprint_divergence(horizontal_mrad: float | None, vertical_mrad: float | None) -> float:
    """Full divergence (rad) of the footprint's equal-area circle: sqrt(θh·θv) of the spec's divergence,
    or :data:`ROBO3D_BEAM_DIVERGENCE_RAD` without one (or with a zero angle)."""
    if horizontal_mrad is None or vertical_mrad is None or horizontal_mrad <= 0 or vertical_mrad <= 0:
        return ROBO3D_BEAM_DIVERGENCE_RAD
    return math.sqrt(horizontal_mrad * vertical_mrad) * 1e-3


class FlakeDraw(NamedTuple):
    """The flakes of a sweep's B beams before the sweep kernel walks them: ``u (B, 2, K)`` float32
    uniforms (the range and the diameter of flake i of beam b: ``u[b, 0, i]``, ``u[b, 1, i]``), and the
    constants that map them (:func:`flake_step`)."""

    u: np.ndarray
    range_cube: float
    share_scale: float


def flake_draw(
    n_beams: int, params: dict[str, float], divergence_rad: float, rng: np.random.Generator,
    k: int = FLAKES_PER_BEAM,
) -> FlakeDraw:  # fmt: skip
    """Draw the flakes of ``n_beams`` beams: one (B, 2, k) float32 block of uniforms from ``rng``. Flake i
    of a beam lies at the i-th arrival "time" E_i of a unit Poisson process (cumulated exponentials)
    mapped to range by inverting the expected count n·π·(θ/2)²·r³/3 (``range_cube`` = 3 / (n·π·(θ/2)²)),
    its diameter exponential of mean 1/Λ (``share_scale`` = 1 / (2Λ·θ/2), so share = (scale·Λ·D / r)²)."""
    n, lam = snow_number_density(params)
    half = 0.5 * divergence_rad
    u = rng.random((n_beams, 2, k), dtype=np.float32)
    return FlakeDraw(u, 3.0 / (n * math.pi * half * half), 0.5 / (lam * half))


@njit
def flake_step(  # type: ignore[no-untyped-def]
    u_range: float, u_size: float, e: float, range_cube: float, share_scale: float
):
    """The next flake after Poisson "time" ``e``: (its time, range r (m), occluded share
    min(1, (D/2)² / (r·θ/2)²), echo share ξ(r)·share), from its two uniforms."""
    e = e - math.log1p(-u_range)
    r = (range_cube * e) ** (1.0 / 3.0)
    x = share_scale * -math.log1p(-u_size) / r if r > 0.0 else np.inf
    share = min(1.0, x * x)
    xi = min(max((r - SNOW_OVERLAP_START_M) / (SNOW_OVERLAP_FULL_M - SNOW_OVERLAP_START_M), 0.0), 1.0)
    return e, r, share, share * xi


@njit
def _walk_flakes(u: np.ndarray, range_cube: float, share_scale: float):  # type: ignore[no-untyped-def]
    B, K = u.shape[0], u.shape[2]
    r_out = np.empty((B, K))
    w_out = np.empty((B, K))
    t_out = np.empty((B, K))
    for b in range(B):
        e, trans = 0.0, 1.0
        for i in range(K):
            e, r, share, echo = flake_step(float(u[b, 0, i]), float(u[b, 1, i]), e, range_cube, share_scale)
            r_out[b, i], w_out[b, i] = r, echo * trans
            trans *= 1.0 - share
            t_out[b, i] = trans
    return r_out, w_out, t_out


def draw_flakes(
    n_beams: int, params: dict[str, float], divergence_rad: float, rng: np.random.Generator,
    k: int = FLAKES_PER_BEAM,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The nearest ``k`` flakes of each of ``n_beams`` beams, as the sweep kernel sees them from the same
    draw (:func:`flake_draw`): (range (B, k) m, ascending; echo weight (B, k): share·ξ(r)·(share left by
    nearer flakes), in units of a full beam, times :data:`SNOW_REFLECTIVITY` for the power; transmission
    (B, k): the share of the beam that passes flakes 0..i), float64."""
    d = flake_draw(n_beams, params, divergence_rad, rng, k)
    return _walk_flakes(d.u, d.range_cube, d.share_scale)


def snow_tail_extinction(params: dict[str, float]) -> float:
    """Mean occluded share of a beam per metre by flakes that each occlude a small share:
    n·π·<D²>/4 = n·π/(2Λ²) (exponential sizes: <D²> = 2/Λ²); for a Poisson process of flakes the expected
    transmission over Δr is exp(−that·Δr), independent of the footprint (1/m)."""
    n, lam = snow_number_density(params)
    return n * math.pi / (2.0 * lam * lam)


def expected_flakes(params: dict[str, float], divergence_rad: float, range_m: float) -> float:
    """Expected number of flakes within ``range_m`` of the sensor along one beam: n·π·(θ/2)²·R³/3."""
    n, _ = snow_number_density(params)
    return n * math.pi * (0.5 * divergence_rad) ** 2 * range_m**3 / 3.0


# ----------------------------------------------------------------------------------------- wet ground


def wet_share(params: dict[str, float]) -> float:
    """f = clip(water height / pavement depth, 0, 1), the share of the road under water."""
    try:
        h, d = float(params["water_height_mm"]), float(params["pavement_depth_mm"])
    except KeyError as e:
        raise UserError(
            f"condition wet_ground: parameter {e.args[0]!r} missing; use the registry's wet_ground params"
        ) from None
    if not d > 0:
        raise UserError(f"condition wet_ground: pavement_depth_mm {d} must be > 0")
    return min(max(h / d, 0.0), 1.0)


def wet_geoms(geom_class: np.ndarray, params: dict[str, float]) -> np.ndarray:
    """(G,) float64 covered share f of each geom of classes ``geom_class (G,)``: :func:`wet_share` on the
    :data:`GROUND_CLASSES`, 0 elsewhere."""
    ground = np.isin(np.asarray(geom_class), [SIM_INDEX[c] for c in GROUND_CLASSES])
    return np.where(ground, wet_share(params), 0.0)


@njit
def fresnel_reflectance(cos_incidence: float, n1: float, n2: float) -> float:
    """Unpolarised Fresnel power reflectance (R_s + R_p)/2 from index ``n1`` into ``n2`` at an incidence
    of |cos θ| = ``cos_incidence`` (Born & Wolf, Principles of Optics, §1.5; 0.020 at normal incidence
    for air → water, 1 at grazing); total internal reflection gives 1."""
    ci = min(abs(cos_incidence), 1.0)
    si = math.sqrt(max(0.0, 1.0 - ci * ci))
    st = n1 / n2 * si
    if st >= 1.0:
        return 1.0
    ct = math.sqrt(1.0 - st * st)
    rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
    rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    return 0.5 * (rs * rs + rp * rp)
