"""Sensor realism: range noise, intensity and ray drop, as compiled per-return formulas.

Intensity and drop are a numba function of one return (:func:`intensity_and_keep_one`; the sweep
kernel, :mod:`.kernels`, calls :func:`intensity_and_survives`, the same decision against its uniform
without most of the physical drop's pows) inside its loop over rays; the array functions below apply
the same compiled code to arrays (for inspection and tests). Range noise is drawn for the whole sweep
grid at once (vectorised Box-Muller) as unit-free N(0, ``range_std_m``²) values that the kernel scales
per return by :func:`range_noise_factor`. Nothing draws random numbers except through the ``rng``
passed to the ``draw_*`` functions, so the same seed gives the same sweep.

Models (parameters from :mod:`tolid_sim.spec`). ρ is the material's diffuse reflectivity in [0, 1],
g ≥ 0 its retroreflective gain (``CompiledScene.geom_retro``: the echo of a retroreflector relative to
that of a white Lambertian surface, ρ = 1, at the same incidence; 0 for a diffuse surface), θ the
incidence angle, a the atmospheric attenuation (1/m), w the share of the beam's power in the echo:

- received power P = w·(ρ + g)·|cos θ|·exp(−2a·d) (:func:`received_power` is P / d² for w = 1);
- noise (``constant``): measured range = true range + N(0, ``range_std_m``²) along the ray;
  (``snr``): the standard deviation is ``range_std_m``·sqrt(SNR_ref / SNR), SNR = P / d² and SNR_ref that
  of the datasheet's reference target (``reference_reflectivity`` at ``reference_range_m``, normal
  incidence): the timing jitter of a pulsed time-of-flight receiver falls as 1/sqrt(SNR) in the
  shot-noise limit (Cramér-Rao bound of the echo's arrival time; e.g. Ouster's datasheets give range
  precision growing with range and falling with reflectivity);
- intensity (``carla``): I = exp(−a·d); (``physical``, raw received power, e.g. KITTI remission):
  I = min(P, 1); (``calibrated``, the sensor's range-compensated reflectivity byte, Velodyne HDL-32E /
  HDL-64E, Hesai, Ouster): I = V / 255 with V = 100·w·ρ·|cos θ| in [0, 100] for a diffuse surface and
  V = 101 + 154·min(1, ln(1 + w·g·|cos θ|) / ln(1 + :data:`RETRO_GAIN_FULL_SCALE`)) in [101, 255] for
  a retroreflector (g > 0). The split is the HDL-32E User's Manual's ("Intensity Data": 0-100 = 0-100 %
  reflectivity of a diffuse surface, 101-255 = reflection from a retroreflector, 255 an ideal clean
  retroreflector); the log map inside the band is ours. The sensor compensates range, not the
  incidence angle it cannot know, so a tilted diffuse surface reads ρ·|cos θ|. All in [0, 1] before
  ``scale``;
- drop (``carla``, CARLA ``sensor.lidar.ray_cast`` semantics): a return is dropped with probability
  ``general_rate``; a survivor with I < ``intensity_limit`` is kept with probability α·I + β,
  α = ``zero_intensity`` / ``intensity_limit``, β = 1 − ``zero_intensity``. I is this sweep's intensity
  in [0, 1]; with ``intensity.model = carla`` that is exactly CARLA's;
- drop (``physical``): SNR = P / d² (d at least 1 µm); a return survives with probability
  (1 − ``general_rate``) · σ((ln SNR − ln ``snr_threshold``) / ``softness``), σ the logistic, evaluated as
  1 / (1 + (threshold / SNR)^(1/softness)) (SNR 0 gives exactly 0). :func:`detection_range` inverts it
  for a datasheet's "range at reflectivity" figure, :func:`snr_threshold_for` fits the threshold to one.

Adverse conditions change only the echoes' weights w and add echoes (:mod:`.weather`, :mod:`.kernels`):
fog multiplies w by exp(−2α·d) on top of the clear-air a (so a calibrated sensor, which compensates range
for clear air only, reads a fogged target darker, as Hahner et al. ICCV 2021 scale intensities), a wet
road by (1 − f) + f·(1 − R(θ))², flakes by the share they pass; the formulas above are unchanged.

The presets' attenuation is clear-air extinction from Kim's model (Kim, McArthur & Korevaar, "Comparison
of laser beam propagation at 785 nm and 1550 nm in fog and haze for optical wireless communications",
Proc. SPIE 4214, 2001): σ(λ) = (3.91 / V)·(λ / 550 nm)^(−q), q = 1.3 for a visibility V of 6-50 km
(as implemented in Ghassemlooy, Popoola & Rajbhandari, "Optical Wireless Communications: System and
Channel Modelling with MATLAB", Program 3.5); :func:`clear_air_extinction`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..spec import Drop, Intensity, Noise
from .errors import LidarError
from .jit import njit

INTENSITY_CARLA, INTENSITY_PHYSICAL, INTENSITY_CALIBRATED = 0, 1, 2
DROP_NONE, DROP_CARLA, DROP_PHYSICAL = 0, 1, 2
NOISE_CONSTANT, NOISE_SNR = 0, 1

RETRO_GAIN_FULL_SCALE = 1000.0
"""Retro gain g stored as 255 (the HDL-32E manual's "ideal reflection of the retro-reflector"): a clean
microprismatic sign sheeting returns ~10³ times a white Lambertian surface (coefficient of
retroreflection of several hundred cd·lx⁻¹·m⁻² against 1/π for the Lambertian; approx.)."""
CALIBRATED_DIFFUSE_MAX, CALIBRATED_RETRO_MIN, CALIBRATED_MAX = 100.0, 101.0, 255.0
MAX_NOISE_FACTOR = 1000.0
"""Cap of :func:`range_noise_factor` (reached at SNR = 1e-6·SNR_ref, far below any detection)."""
VISIBILITY_CLEAR_KM = 23.0
"""Visibility of the presets' clear air (km): a clear day, inside Kim's 6-50 km band (q = 1.3)."""


def clear_air_extinction(wavelength_nm: float, visibility_km: float = VISIBILITY_CLEAR_KM) -> float:
    """Atmospheric extinction (1/m, of intensity: I = I0·exp(−σ·d)) at ``wavelength_nm`` for a visibility
    of ``visibility_km`` by Kim's model: σ = (3.91 / V)·(λ / 550)^(−q) per km, q = 1.6 (V > 50 km), 1.3
    (6-50 km), 0.16·V + 0.34 (1-6 km), V − 0.5 (0.5-1 km), 0 below (module docstring for the sources).
    905 nm at 23 km gives 8.90e-5 /m, 865 nm 9.44e-5 /m, 1550 nm 4.42e-5 /m."""
    if not (math.isfinite(wavelength_nm) and wavelength_nm > 0):
        raise LidarError(f"wavelength_nm: {wavelength_nm!r} must be a positive number of nanometres")
    v = visibility_km
    if not (math.isfinite(v) and v > 0):
        raise LidarError(f"visibility_km: {v!r} must be a positive number of kilometres")
    q = 1.6 if v > 50 else 1.3 if v > 6 else 0.16 * v + 0.34 if v > 1 else v - 0.5 if v > 0.5 else 0.0
    return 3.91 / v * (wavelength_nm / 550.0) ** (-q) / 1000.0


class RealismModel(NamedTuple):
    """An intensity, a drop and a noise model as the compiled formulas take them (a numba-compatible
    record, passed whole to :func:`intensity_and_keep_one` and :func:`.kernels.sweep_returns`).

    Attributes:
        intensity_code: :data:`INTENSITY_CARLA`, :data:`INTENSITY_PHYSICAL` or :data:`INTENSITY_CALIBRATED`.
        drop_code: :data:`DROP_NONE`, :data:`DROP_CARLA` or :data:`DROP_PHYSICAL`.
        attenuation: a, the atmospheric attenuation (1/m).
        scale: stored intensity = unit intensity · ``scale``.
        keep_rate: 1 − ``general_rate``, the survival probability before the intensity or SNR test.
        low_slope: α = ``zero_intensity`` / ``intensity_limit`` (carla drop; 0 when the limit is 0).
        low_offset: β = 1 − ``zero_intensity`` (carla drop).
        intensity_limit: below it a carla return is kept with probability α·I + β.
        snr_threshold: the SNR at which a physical return survives half the time.
        sharpness: 1 / ``softness`` of the physical drop's logistic.
        noise_code: :data:`NOISE_CONSTANT` or :data:`NOISE_SNR`.
        noise_ref_snr: SNR_ref = ρ_ref·exp(−2a·d_ref) / d_ref² of the noise's reference target (snr noise).
        certain_below: threshold / SNR below which (threshold / SNR)^(1/softness) < 1e-16, so the physical
            drop's 1 / (1 + that) is exactly 1 in float64 (the pow is skipped, the result unchanged).
    """

    intensity_code: int
    drop_code: int
    attenuation: float
    scale: float
    keep_rate: float
    low_slope: float
    low_offset: float
    intensity_limit: float
    snr_threshold: float
    sharpness: float
    noise_code: int = NOISE_CONSTANT
    noise_ref_snr: float = 1.0
    certain_below: float = 0.0


_INTENSITY_CODES = {
    "carla": INTENSITY_CARLA,
    "physical": INTENSITY_PHYSICAL,
    "calibrated": INTENSITY_CALIBRATED,
}


def realism_model(intensity: Intensity, drop: Drop, noise: Noise | None = None) -> RealismModel:
    """The :class:`RealismModel` of a spec's ``intensity``, ``drop`` and ``noise`` sections (None: constant
    noise); every parameter a Python float, so one compiled specialisation serves every spec."""
    alpha = drop.zero_intensity / drop.intensity_limit if drop.intensity_limit > 0 else 0.0
    d_code = {"none": DROP_NONE, "carla": DROP_CARLA, "physical": DROP_PHYSICAL}[drop.model]
    a = float(intensity.atmosphere_attenuation)
    noise_code, ref_snr = NOISE_CONSTANT, 1.0
    if noise is not None and noise.model == "snr":
        d_ref = float(noise.reference_range_m)
        noise_code = NOISE_SNR
        ref_snr = float(noise.reference_reflectivity) * math.exp(-2.0 * a * d_ref) / (d_ref * d_ref)
    return RealismModel(
        intensity_code=_INTENSITY_CODES[intensity.model],
        drop_code=d_code,
        attenuation=a,
        scale=float(intensity.scale),
        keep_rate=float(1.0 - drop.general_rate),
        low_slope=float(alpha),
        low_offset=float(1.0 - drop.zero_intensity),
        intensity_limit=float(drop.intensity_limit),
        snr_threshold=float(drop.snr_threshold),
        sharpness=float(1.0 / drop.softness),
        certain_below=float(1e-16**drop.softness),
        noise_code=noise_code,
        noise_ref_snr=float(ref_snr),
    )


@njit
def range_noise_factor(m: RealismModel, power: float) -> float:
    """Multiplier of the unit range noise (N(0, ``range_std_m``²)) of a return whose SNR is ``power``:
    :func:`received_power` times the echo's weight, i.e. w·(ρ + g)·|cos θ|·exp(−2a·d) / d².

    ``constant`` noise: 1. ``snr`` noise: sqrt(SNR_ref / SNR), so σ = ``range_std_m`` at the reference
    target and grows as 1/sqrt(SNR) (module docstring); capped at :data:`MAX_NOISE_FACTOR` (SNR ≤ 0
    gives the cap)."""
    if m.noise_code == NOISE_CONSTANT:
        return 1.0
    ref = m.noise_ref_snr
    if not power > ref / (MAX_NOISE_FACTOR * MAX_NOISE_FACTOR):
        return MAX_NOISE_FACTOR
    return math.sqrt(ref / power)


@njit
def received_power(
    m: RealismModel, dist: float, cos_incidence: float, reflectivity: float, retro: float
) -> float:
    """The received-power term of one full-beam echo at range ``dist`` (m): (ρ + g)·|cos θ|·exp(−2a·d) / d²
    (d at least 1 µm), ρ clipped to [0, 1], g = ``retro`` (the surface's retroreflective gain, 0: diffuse;
    negative read as 0). It is the SNR of the physical drop and of :func:`range_noise_factor` (times the
    echo's weight); the kernel ranks echoes by it (``returns: strongest``); linear in (ρ, g) jointly."""
    d = max(dist, 1e-6)
    return _echo_power(m, d, cos_incidence, reflectivity, retro, 1.0) / (d * d)


@njit
def _echo_power(
    m: RealismModel, d: float, cos_incidence: float, reflectivity: float, retro: float, weight: float
) -> float:
    """w·(ρ + g)·|cos θ|·exp(−2a·d) at range ``d`` (m, already at least 1 µm), ρ clipped to [0, 1] and g
    negative read as 0; the attenuation evaluated in float32 (relative error ~1e-7, half the cost of a
    float64 exp here)."""
    return (
        weight
        * (min(max(reflectivity, 0.0), 1.0) + max(retro, 0.0))
        * abs(cos_incidence)
        * float(math.exp(np.float32(-2.0 * m.attenuation * d)))
    )


@njit
def calibrated_reflectivity(reflectivity: float, retro: float, cos_incidence: float, weight: float) -> float:
    """The calibrated reflectivity byte V in [0, 255] (float) of an echo (module docstring): diffuse
    (g ≤ 0) 100·w·ρ·|cos θ| in [0, 100]; retroreflective (g > 0)
    101 + 154·min(1, ln(1 + w·g·|cos θ|) / ln(1 + :data:`RETRO_GAIN_FULL_SCALE`)) in [101, 255]."""
    c, w = abs(cos_incidence), min(max(weight, 0.0), 1.0)
    if retro > 0.0:
        s = math.log1p(w * retro * c) / math.log1p(RETRO_GAIN_FULL_SCALE)
        return CALIBRATED_RETRO_MIN + (CALIBRATED_MAX - CALIBRATED_RETRO_MIN) * min(s, 1.0)
    return CALIBRATED_DIFFUSE_MAX * w * min(max(reflectivity, 0.0), 1.0) * min(c, 1.0)


@njit
def _intensity_and_keep_parts(
    m: RealismModel, dist: float, cos_incidence: float, reflectivity: float, retro: float, weight: float
) -> tuple[float, float, float]:
    """(unit intensity, p, ratio) of :func:`intensity_and_keep_one`: its keep probability is p when
    ``ratio`` < 0, else p / (1 + ratio^sharpness) (the physical drop's logistic, p = ``keep_rate``)."""
    i_code, d_code, a = m.intensity_code, m.drop_code, m.attenuation
    d = max(dist, 1e-6)
    power = 0.0  # w·(ρ + g)·|cos θ|·exp(−2a·d), needed by the physical models only
    if i_code == INTENSITY_PHYSICAL or d_code == DROP_PHYSICAL:
        power = _echo_power(m, d, cos_incidence, reflectivity, retro, weight)
    if i_code == INTENSITY_CARLA:
        inten = float(math.exp(np.float32(-a * dist)))
    elif i_code == INTENSITY_CALIBRATED:
        inten = calibrated_reflectivity(reflectivity, retro, cos_incidence, weight) / CALIBRATED_MAX
    else:
        inten = power
    inten = min(max(inten, 0.0), 1.0)
    if d_code == DROP_NONE:
        return inten, 1.0, -1.0
    base = m.keep_rate
    if d_code == DROP_CARLA:
        if inten < m.intensity_limit:
            return inten, base * min(max(m.low_slope * inten + m.low_offset, 0.0), 1.0), -1.0
        return inten, base, -1.0
    if not power > 0.0:  # SNR = power / d² is 0
        return inten, 0.0, -1.0
    noise_floor = m.snr_threshold * d * d  # threshold / SNR = threshold · d² / power
    if m.sharpness == 1.0:
        return inten, base * power / (power + noise_floor), -1.0
    ratio = noise_floor / power  # threshold / SNR
    if ratio < m.certain_below:  # ratio^(1/softness) < 1e-16: 1 + it is exactly 1.0, skip the pow
        return inten, base, -1.0
    return inten, base, ratio


@njit
def intensity_and_keep_one(
    m: RealismModel,
    dist: float,
    cos_incidence: float,
    reflectivity: float,
    retro: float = 0.0,
    weight: float = 1.0,
) -> tuple[float, float]:
    """(unit intensity in [0, 1], keep probability in [0, 1]) of one echo at range ``dist`` (m) under
    the model ``m``; ``retro`` is the surface's retroreflective gain g (0: a diffuse surface); ``weight``
    in (0, 1] the share of the beam's power in this echo (divergence sub-rays that met this surface,
    times the two-way transmission of a surface in front): it scales the received power, hence the
    physical intensity, the calibrated reflectivity and the SNR (formulas in the module docstring).

    The power (:func:`_echo_power`) is evaluated once, shared by the physical intensity and the
    physical SNR."""
    inten, p, ratio = _intensity_and_keep_parts(m, dist, cos_incidence, reflectivity, retro, weight)
    if ratio < 0.0:
        return inten, p
    # (threshold / SNR)^(1/softness) may overflow to inf: a sure drop, as it should be
    return inten, p / (1.0 + ratio**m.sharpness)


@njit
def intensity_and_survives(
    m: RealismModel,
    u: float,
    dist: float,
    cos_incidence: float,
    reflectivity: float,
    retro: float = 0.0,
    weight: float = 1.0,
) -> tuple[float, bool]:
    """(unit intensity, ``u < keep``) for the echo and ``keep`` of :func:`intensity_and_keep_one`, bit
    for bit the same decision for a uniform ``u`` in [0, 1], with the physical drop's power
    ratio^(1/softness) evaluated only where :func:`logistic_survives` cannot decide without it."""
    inten, p, ratio = _intensity_and_keep_parts(m, dist, cos_incidence, reflectivity, retro, weight)
    if ratio < 0.0:
        return inten, u < p
    return inten, logistic_survives(u, p, ratio, m.sharpness)


_BRACKET_MARGIN = 1e-9
"""Relative slack of :func:`logistic_survives`'s bracket tests: far above the rounding of its few
products (n + 1 of them, about 1e-16 each) and of the exact expression (a few ulp)."""


@njit
def logistic_survives(u: float, base: float, ratio: float, sharpness: float) -> bool:
    """``u < base / (1.0 + ratio**sharpness)`` exactly as float64 evaluates it, for ``u`` in [0, 1],
    ``base`` in [0, 1] and ``ratio`` > 0, with the pow evaluated only where a bracket cannot decide:
    with n = floor(sharpness) < 32, ratio^sharpness lies between ratio^n and ratio^(n + 1) (products,
    no pow), so u·(1 + either) against ``base`` (with :data:`_BRACKET_MARGIN`) settles it unless u lies
    between the two thresholds they give (near the logistic's middle, or a NaN product)."""
    if sharpness < 32.0:
        n = int(sharpness)
        lo, sq = 1.0, ratio
        while n > 0:  # lo = ratio^n by squaring
            if n & 1:
                lo *= sq
            sq *= sq
            n >>= 1
        hi = lo * ratio
        if ratio < 1.0:
            lo, hi = hi, lo
        if u * (1.0 + lo) > base * (1.0 + _BRACKET_MARGIN):
            return False  # u above base / (1 + lo) >= the keep probability
        if u * (1.0 + hi) < base * (1.0 - _BRACKET_MARGIN):
            return True  # u below base / (1 + hi) <= the keep probability
    return u < base / (1.0 + ratio**sharpness)


def draw_noise_uniforms(n: int, std: float, rng: np.random.Generator) -> np.ndarray | None:
    """(2, ceil(n / 2)) float32 uniforms in [0, 1) from which :func:`noise_of` makes the range noise of
    n rays, or None when ``std`` is 0 (nothing drawn)."""
    if std <= 0:
        return None
    return rng.random((2, (n + 1) // 2), dtype=np.float32)


def noise_of(uniforms: np.ndarray | None, std: float, start: int, stop: int) -> np.ndarray | None:
    """(stop − start,) float32 range noise N(0, std²) in metres of rays [start, stop) of the grid whose
    :func:`draw_noise_uniforms` are ``uniforms`` (None: no noise). Box-Muller on float32 uniforms (half
    the cost of the ziggurat): pair p gives ray p its cosine half and ray p + ceil(n / 2) its sine half,
    so any split of the grid into ranges gives the same values."""
    if uniforms is None:
        return None
    half = uniforms.shape[1]
    parts = []
    for lo, hi, wave, shift in ((start, min(stop, half), np.cos, 0), (max(start, half), stop, np.sin, half)):
        if hi > lo:
            u0, u1 = uniforms[0, lo - shift : hi - shift], uniforms[1, lo - shift : hi - shift]
            rho = np.sqrt(np.float32(-2.0) * np.log1p(-u0))  # 1 - u in (0, 1]: finite
            rho *= np.float32(std)
            parts.append(rho * wave(u1 * np.float32(2.0 * np.pi)))
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.empty(0, np.float32)


def draw_noise(n: int, std: float, rng: np.random.Generator) -> np.ndarray | None:
    """(n,) float32 range noise N(0, std²) in metres, or None when ``std`` is 0 (nothing drawn)."""
    return noise_of(draw_noise_uniforms(n, std, rng), std, 0, n)


def draw_uniform(n: int, drop: Drop, rng: np.random.Generator) -> np.ndarray | None:
    """(n,) float32 uniforms in [0, 1) for the drop decision, or None for ``model: none``."""
    if drop.model == "none":
        return None
    return rng.random(n, dtype=np.float32)


@njit
def _intensity_and_keep_arrays(
    m: RealismModel, dist: np.ndarray, cos_inc: np.ndarray, refl: np.ndarray, retro: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    n = dist.shape[0]
    inten, keep = np.empty(n), np.empty(n)
    for i in range(n):
        inten[i], keep[i] = intensity_and_keep_one(m, dist[i], cos_inc[i], refl[i], retro[i])
    return inten, keep


def intensity_and_keep(
    model: Intensity,
    drop: Drop,
    dist: np.ndarray,
    cos_incidence: np.ndarray,
    reflectivity: np.ndarray,
    retro: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(unit intensity in [0, 1], keep probability in [0, 1]) float64 arrays of full-beam returns at
    ranges ``dist`` (m), incidence cosines, reflectivities and retro gains (arrays broadcast to one
    shape; ``retro`` 0: diffuse)."""
    m = realism_model(model, drop)
    arrays = (np.asarray(x, dtype=np.float64) for x in (dist, cos_incidence, reflectivity, retro))
    d, c, r, g = np.broadcast_arrays(*arrays)
    shape = d.shape
    inten, keep = _intensity_and_keep_arrays(m, d.ravel(), c.ravel(), r.ravel(), g.ravel())
    return inten.reshape(shape), keep.reshape(shape)


def unit_intensity(
    model: Intensity,
    dist: np.ndarray,
    cos_incidence: np.ndarray,
    reflectivity: np.ndarray,
    retro: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Return intensity in [0, 1] (multiply by ``model.scale`` for the stored value)."""
    return intensity_and_keep(model, Drop(), dist, cos_incidence, reflectivity, retro)[0]


def keep_probability(
    model: Intensity,
    drop: Drop,
    dist: np.ndarray,
    cos_incidence: np.ndarray,
    reflectivity: np.ndarray,
    retro: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Probability in [0, 1] that each return survives the drop model (1 everywhere for ``none``);
    ``carla`` drop reads the intensity of ``model``, ``physical`` drop its attenuation."""
    return intensity_and_keep(model, drop, dist, cos_incidence, reflectivity, retro)[1]


def _check_target(reflectivity: float, p: float, attenuation: float) -> None:
    if not 0.0 < reflectivity <= 1.0:
        raise LidarError(f"reflectivity: {reflectivity} is outside (0, 1]; give a fraction such as 0.1")
    if not 0.0 < p < 1.0:
        raise LidarError(f"p: {p} is outside (0, 1); give a detection probability such as 0.5")
    if not (math.isfinite(attenuation) and attenuation >= 0.0):
        raise LidarError(f"atmosphere_attenuation: {attenuation} is negative; give a value >= 0 (1/m)")


def snr_threshold_for(
    reflectivity: float, range_m: float, attenuation: float, softness: float = 1.0, p: float = 0.5
) -> float:
    """The ``snr_threshold`` T at which a Lambertian target of ``reflectivity`` ρ at normal incidence and
    ``range_m`` d passes the physical drop's SNR test with probability ``p``:
    T = ρ·exp(−2a·d) / d² · ((1 − p) / p)^``softness`` (σ((ln SNR − ln T) / softness) = p solved for T;
    ``general_rate`` left out as in :func:`detection_range`). Raises LidarError on a bad input."""
    _check_target(reflectivity, p, attenuation)
    if not (math.isfinite(range_m) and range_m > 0):
        raise LidarError(f"range_m: {range_m!r} must be a positive number of metres")
    snr = reflectivity * math.exp(-2.0 * attenuation * range_m) / (range_m * range_m)
    return snr * ((1.0 - p) / p) ** softness


def detection_range(reflectivity: float, drop: Drop, attenuation: float, p: float = 0.5) -> float:
    """The range d (m) at which a Lambertian target of ``reflectivity`` ρ at normal incidence passes the
    ``physical`` drop's SNR test with probability ``p``: the root of

        ρ · exp(−2a·d) / d² = T · ((1 − p) / p)^(−``softness``),   T = ``snr_threshold``,

    i.e. σ((ln SNR − ln T) / softness) = p, with a = ``attenuation`` (1/m, the intensity section's
    ``atmosphere_attenuation``). For a = 0 and p = 0.5 it is sqrt(ρ / T). ``general_rate`` is a
    range-independent loss and is left out (the return survives there with probability
    (1 − general_rate) · p): a datasheet's "range at ρ" is the SNR limit. The left side falls
    monotonically in d, so the root is found by bisection on [0, sqrt(ρ / T')] (relative tolerance 1e-12).
    Raises LidarError for ρ outside (0, 1], p outside (0, 1), a < 0 or a drop model other than physical."""
    if drop.model != "physical":
        raise LidarError(f"drop.model: detection_range needs the physical drop model, not {drop.model!r}")
    _check_target(reflectivity, p, attenuation)
    target = drop.snr_threshold * ((1.0 - p) / p) ** (-drop.softness)  # the SNR at which σ = p
    log_excess = math.log(reflectivity / target)  # ln ρ − ln T' = 2a·d + 2 ln d at the root
    lo, hi = 0.0, math.exp(0.5 * log_excess)  # at hi: 2 ln hi = log_excess, so the left side ≤ T'
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= 0.0 or 2.0 * attenuation * mid + 2.0 * math.log(mid) < log_excess:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)
