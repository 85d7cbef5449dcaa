"""Realism: noise and drop statistics match their parameters, intensity follows its model, divergence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tolid_sim.lidar import LidarSweep, embree_available, make_backend, simulate_sweep
from tolid_sim.lidar.testing import TINY_EGO, GeomDef, make_lidar, make_scene, plane_scene

BACKEND = "embree" if embree_available() else "mujoco"
H = 2.0  # sensor height above the plane
ELEV = (-30.0, -3.0)
CH, COLS = 10, 720


def _plane_sweep(seed: int = 0, reflectivity: float = 0.3, **extra: object) -> LidarSweep:
    scene = plane_scene(reflectivity=reflectivity)
    lidar = make_lidar(CH, COLS, elevation=ELEV, height=H, range_m={"min": 0.1, "max": 200.0}, **extra)
    b = make_backend(BACKEND, scene, threads=1)
    return simulate_sweep(scene, scene.new_data(), lidar, 1.0, np.random.default_rng(seed), b)


def _true_range(ring: np.ndarray) -> np.ndarray:
    elev = np.deg2rad(np.linspace(*ELEV, CH))
    return H / np.sin(-elev[ring])


def _cos_incidence(ring: np.ndarray) -> np.ndarray:
    return np.sin(-np.deg2rad(np.linspace(*ELEV, CH))[ring])


def test_gaussian_range_noise_statistics() -> None:
    std = 0.05
    s = _plane_sweep(noise={"range_std_m": std})
    assert len(s) == CH * COLS
    resid = s.range_m.astype(np.float64) - _true_range(s.ring)
    n = len(resid)
    assert abs(resid.mean()) < 4 * std / math.sqrt(n)
    assert abs(resid.std() / std - 1) < 4 / math.sqrt(2 * n)
    # Noise moves points along their ray: the direction is unchanged.
    d = s.points / np.linalg.norm(s.points, axis=1, keepdims=True)
    elev = np.deg2rad(np.linspace(*ELEV, CH))[s.ring]
    np.testing.assert_allclose(np.arcsin(d[:, 2]), elev, atol=1e-5)


def _assert_counts(s: LidarSweep, p_ring: np.ndarray) -> None:
    """Per-ring and total kept counts within 4 sigma of a Binomial(COLS, p) per ring."""
    counts = np.bincount(s.ring, minlength=CH)
    expected, var = COLS * p_ring, COLS * p_ring * (1 - p_ring)
    assert np.all(np.abs(counts - expected) <= 4 * np.sqrt(var) + 1e-9), (counts, expected)
    assert abs(counts.sum() - expected.sum()) <= 4 * math.sqrt(var.sum())
    assert s.n_dropped == s.n_hits - len(s)


def test_carla_drop_statistics() -> None:
    a, g, limit, zero = 0.004, 0.25, 0.99, 0.4
    s = _plane_sweep(
        seed=3,
        intensity={"model": "carla", "atmosphere_attenuation": a, "scale": 1.0},
        drop={"model": "carla", "general_rate": g, "intensity_limit": limit, "zero_intensity": zero},
    )
    intensity = np.exp(-a * _true_range(np.arange(CH)))
    keep = np.where(intensity < limit, zero / limit * intensity + (1 - zero), 1.0)
    _assert_counts(s, (1 - g) * keep)


def test_physical_drop_statistics() -> None:
    a, g, thr, soft, rho = 0.004, 0.05, 2e-3, 0.5, 0.3
    s = _plane_sweep(
        seed=4,
        reflectivity=rho,
        intensity={"model": "physical", "atmosphere_attenuation": a},
        drop={"model": "physical", "general_rate": g, "snr_threshold": thr, "softness": soft},
    )
    d = _true_range(np.arange(CH))
    snr = rho * _cos_incidence(np.arange(CH)) * np.exp(-2 * a * d) / d**2
    p = (1 - g) / (1 + np.exp(-(np.log(snr) - np.log(thr)) / soft))
    assert p.min() < 0.2 and p.max() > 0.8  # the threshold falls inside the ring span
    _assert_counts(s, p)


@pytest.mark.parametrize("model", ["physical", "carla"])
def test_intensity_model(model: str) -> None:
    a, scale = 0.01, 255.0
    rho = 0.6
    s = _plane_sweep(
        reflectivity=rho, intensity={"model": model, "atmosphere_attenuation": a, "scale": scale}
    )
    d = _true_range(s.ring)
    if model == "physical":
        expected = scale * rho * _cos_incidence(s.ring) * np.exp(-2 * a * d)
    else:
        expected = scale * np.exp(-a * d)
    np.testing.assert_allclose(s.intensity, expected, rtol=1e-4)
    assert s.intensity.min() >= 0 and s.intensity.max() <= scale


def test_reflectivity_scales_physical_intensity() -> None:
    hi, lo = _plane_sweep(reflectivity=0.8), _plane_sweep(reflectivity=0.2)
    np.testing.assert_allclose(hi.intensity, 4 * lo.intensity, rtol=1e-4)


def test_min_max_range() -> None:
    scene = make_scene(
        [
            GeomDef("box", (0.1, 30.0, 10.0), (20.0, 0.0, 5.0)),
            GeomDef("box", (0.1, 30.0, 10.0), (-80.0, 0.0, 5.0)),
        ],
        ego_size=TINY_EGO,
    )
    lidar = make_lidar(4, 360, elevation=(-1.0, 1.0), range_m={"min": 1.0, "max": 50.0})
    s = simulate_sweep(
        scene, scene.new_data(), lidar, 1.0, np.random.default_rng(0), make_backend(BACKEND, scene, 1)
    )
    assert len(s) > 0 and s.range_m.min() >= 1.0 and s.range_m.max() <= 50.0
    assert (s.points[:, 0] > 0).all()  # the far wall behind is out of range


def test_divergence_nearest_return_wins() -> None:
    pole = GeomDef("cylinder", (0.05, 5.0), (10.0, 0.0, 5.0), sim_class="pole", instance=9)
    wall = GeomDef("box", (0.1, 30.0, 10.0), (30.0, 0.0, 5.0), sim_class="wall", instance=1)
    scene = make_scene([pole, wall], ego_size=TINY_EGO)
    b = make_backend(BACKEND, scene, threads=1)
    counts = {}
    for subrays in (1, 7):
        lidar = make_lidar(
            2, 400, fov_deg=20.0, elevation=(-0.5, 0.5), height=2.0,
            divergence={"horizontal_mrad": 20.0, "vertical_mrad": 1.0, "subrays": subrays},
        )  # fmt: skip
        s = simulate_sweep(scene, scene.new_data(), lidar, 1.0, np.random.default_rng(0), b)
        on_pole = s.instance == 9
        counts[subrays] = on_pole.sum()
        r = s.range_m[on_pole]  # the pole's surface lies 9.95 ... 10.0 m away
        assert r.min() >= 9.95 - 0.003 and r.max() <= 10.0 + 1e-3
        np.testing.assert_allclose(np.linalg.norm(s.points, axis=1), s.range_m, rtol=1e-5)
    # 0.1 m pole at 10 m spans 10 mrad; ±10 mrad of divergence widens it by ~20 mrad of columns.
    assert counts[7] > 2 * counts[1]


@pytest.mark.parametrize("softness", [1.0, 0.5, 2.0])
def test_physical_keep_probability_is_the_logistic_of_the_log_snr_ratio(softness: float) -> None:
    from tolid_sim.lidar import realism
    from tolid_sim.spec import Drop, Intensity

    drop = Drop(model="physical", general_rate=0.02, snr_threshold=1e-5, softness=softness)
    model = Intensity(model="physical", atmosphere_attenuation=0.004)
    d = np.linspace(0.5, 150.0, 200).astype(np.float32)
    cos = np.linspace(0.05, 1.0, 200).astype(np.float32)
    refl = np.full(200, 0.4, np.float32)
    snr = 0.4 * cos.astype(np.float64) * np.exp(-2 * 0.004 * d.astype(np.float64)) / d.astype(np.float64) ** 2
    expected = 0.98 / (1 + np.exp(-(np.log(snr) - np.log(1e-5)) / softness))
    got = realism.keep_probability(model, drop, d, cos, refl)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7)
    inten, keep = realism.intensity_and_keep(model, drop, d, cos, refl)  # one pass gives both
    np.testing.assert_allclose(keep, expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(inten, realism.unit_intensity(model, d, cos, refl), rtol=1e-6)
    np.testing.assert_allclose(inten, 0.4 * cos * np.exp(-2 * 0.004 * d.astype(np.float64)), rtol=1e-6)
    assert np.all(realism.keep_probability(model, drop, d, cos * 0, refl) == 0)  # no power: dropped


def test_logistic_survives_decides_as_the_expression_bit_for_bit() -> None:
    """The sweep kernel's drop test (no pow where a bracket decides) gives u < base / (1 + ratio^s)
    exactly, for uniforms anywhere, at the float32 neighbours of the threshold itself, at 0, and for
    ratios from 1e-300 to 1e300, 0, the smallest subnormal and inf; and intensity_and_survives agrees
    with intensity_and_keep_one on the physical drop's whole range."""
    from numba import njit

    from tolid_sim.lidar import realism
    from tolid_sim.spec import Drop, Intensity

    @njit
    def mismatches(u, base, ratio, s):  # type: ignore[no-untyped-def]
        bad = 0
        for i in range(u.shape[0]):
            if realism.logistic_survives(u[i], base[i], ratio[i], s[i]) != (
                u[i] < base[i] / (1.0 + ratio[i] ** s[i])
            ):
                bad += 1
        return bad

    rng = np.random.default_rng(2)
    n = 400_000
    base = rng.choice([0.98, 1.0, 0.5, 0.0], n)
    s = rng.choice([1 / 0.135, 1.5, 2.0, 7.0, 31.9, 40.0, 0.1], n)
    with np.errstate(all="ignore"):
        for ratio in (
            np.exp(rng.uniform(-690, 690, n)),
            np.exp(rng.uniform(-3, 3, n)),
            rng.choice([0.0, 5e-324, 1e-310, np.inf, 1.0, 1e300, 1e-300], n),
        ):
            p = base / (1 + ratio**s)
            at = p.astype(np.float32)
            for u in (rng.random(n, dtype=np.float32), at, np.nextafter(at, np.float32(2)), np.zeros(n), p):
                assert mismatches(u.astype(np.float64), base, ratio, s) == 0
    m = realism.realism_model(
        Intensity(model="physical"),
        Drop(model="physical", general_rate=0.02, snr_threshold=4e-5, softness=0.135),
    )
    d = rng.uniform(0.5, 300.0, 20_000)
    cos, u = rng.uniform(0.0, 1.0, 20_000), rng.random(20_000, dtype=np.float32).astype(np.float64)
    for i in range(d.size):
        inten, keep = realism.intensity_and_keep_one(m, d[i], cos[i], 0.3, 0.0, 1.0)
        assert realism.intensity_and_survives(m, u[i], d[i], cos[i], 0.3, 0.0, 1.0) == (inten, u[i] < keep)


def test_carla_keep_probability_reads_the_sweep_intensity() -> None:
    from tolid_sim.lidar import realism
    from tolid_sim.spec import Drop, Intensity

    drop = Drop(model="carla", general_rate=0.1, intensity_limit=0.8, zero_intensity=0.4)
    d = np.array([1.0, 50.0, 100.0, 400.0])
    cos, refl = np.full(4, 0.5), np.full(4, 0.9)
    for model in (Intensity(model="carla", atmosphere_attenuation=0.004), Intensity(model="physical")):
        inten = realism.unit_intensity(model, d, cos, refl)
        expected = 0.9 * np.where(inten < 0.8, 0.4 / 0.8 * inten + 0.6, 1.0)
        np.testing.assert_allclose(realism.keep_probability(model, drop, d, cos, refl), expected, rtol=1e-6)
    np.testing.assert_allclose(
        realism.unit_intensity(Intensity(model="carla", atmosphere_attenuation=0.004), d, cos, refl),
        np.exp(-0.004 * d),
        rtol=1e-6,
    )


def test_range_noise_is_gaussian_and_seeded() -> None:
    from scipy import stats

    from tolid_sim.lidar import realism

    std, n = 0.03, 200_001  # odd: the last ray uses half of a Box-Muller pair
    x32 = realism.draw_noise(n, std, np.random.default_rng(5))
    assert x32 is not None and x32.dtype == np.float32 and x32.shape == (n,)
    x = x32.astype(np.float64)
    assert abs(x.mean()) < 4 * std / math.sqrt(n)
    assert abs(x.std() / std - 1) < 4 / math.sqrt(2 * n)
    assert stats.kstest(x / std, "norm").pvalue > 1e-3
    half = (n + 1) // 2  # cosine and sine halves of the Box-Muller pairs are uncorrelated
    assert abs(np.corrcoef(x[: n - half], x[half:])[0, 1]) < 4 / math.sqrt(n / 2)
    np.testing.assert_array_equal(x32, realism.draw_noise(n, std, np.random.default_rng(5)))
    assert realism.draw_noise(10, 0.0, np.random.default_rng(5)) is None


def test_noise_of_any_split_equals_the_whole_grid() -> None:
    from tolid_sim.lidar import realism

    n = 1001
    u = realism.draw_noise_uniforms(n, 0.02, np.random.default_rng(3))
    whole = realism.noise_of(u, 0.02, 0, n)
    assert u is not None and whole is not None and whole.shape == (n,)
    for cuts in ([0, 500, 1001], [0, 1, 499, 501, 1000, 1001], [0, 320, 640, 1001]):
        parts = [realism.noise_of(u, 0.02, a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        np.testing.assert_array_equal(np.concatenate(parts), whole)
    assert realism.noise_of(u, 0.02, 7, 7).shape == (0,)
    assert realism.noise_of(None, 0.02, 0, n) is None


CALIBRATED_PRESETS = ["nuscenes", "ouster128", "pandaset64", "pandasetgt"]


@pytest.mark.parametrize("preset", CALIBRATED_PRESETS)
def test_calibrated_presets_store_the_retroreflector_band(preset: str) -> None:
    from tolid_sim.lidar import realism
    from tolid_sim.spec import load_rig

    model = load_rig(preset).lidars[0].intensity
    assert model.model == "calibrated" and model.scale == 255.0
    d = np.array([5.0, 60.0, 5.0, 60.0, 30.0, 30.0, 30.0, 30.0])
    cos = np.array([1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 0.2, 1.0])
    refl = np.array([1.0, 0.6, 0.6, 0.6, 0.05, 0.2, 0.2, 0.2])
    retro = np.array([0.0, 0.0, 0.0, 0.0, 1e-3, 50.0, 50.0, 1e6])
    stored = realism.unit_intensity(model, d, cos, refl, retro) * model.scale
    # diffuse: 100 rho |cos|, range-compensated (the same at 5 m and 60 m)
    np.testing.assert_allclose(stored[:4], [100.0, 60.0, 30.0, 30.0], rtol=1e-6)
    # retro: 101 + 154 ln(1 + g |cos|) / ln(1001); g = 1e-3: 101.0223; g = 50: 101 + 154 * 3.931826 / 6.908755
    # = 188.6430; g |cos| = 10: 101 + 154 * 2.397895 / 6.908755 = 154.4506; saturated at 255
    np.testing.assert_allclose(stored[4:], [101.0223, 188.6430, 154.4506, 255.0], atol=1e-3)
    assert stored[:4].max() <= 100.0 and stored[4:].min() >= 101.0


def test_retro_gain_raises_the_received_power_and_the_keep_probability() -> None:
    from tolid_sim.lidar import realism
    from tolid_sim.spec import Drop, Intensity

    a = 1e-3
    model = Intensity(model="physical", atmosphere_attenuation=a, scale=1.0)
    drop = Drop(model="physical", snr_threshold=1e-4, softness=1.0)
    m = realism.realism_model(model, drop)
    # (rho + g) |cos| exp(-2 a d) / d^2 = (0.2 + 3) * 0.5 * exp(-0.04) / 400 = 3.843158e-3
    assert realism.received_power(m, 20.0, 0.5, 0.2, 3.0) == pytest.approx(3.843158e-3, rel=1e-6)
    assert realism.received_power(m, 20.0, 0.5, 0.2, 0.0) == pytest.approx(0.2 * 0.5 * math.exp(-0.04) / 400)
    d, cos, refl = np.array([150.0, 150.0]), np.array([1.0, 1.0]), np.array([0.1, 0.1])
    inten, keep = realism.intensity_and_keep(model, drop, d, cos, refl, np.array([0.0, 9.9]))
    snr = np.array([0.1, 10.0]) * math.exp(-0.3) / 150.0**2  # diffuse 3.29e-6, retro 3.29e-4
    np.testing.assert_allclose(keep, snr / (snr + 1e-4), rtol=1e-6)  # 3.2 % and 76.7 %
    np.testing.assert_allclose(inten, [0.1 * math.exp(-0.3), 1.0], rtol=1e-6)  # raw power clipped to 1


def test_snr_range_noise_law() -> None:
    from tolid_sim.lidar import realism
    from tolid_sim.spec import Drop, Intensity, Noise

    a = 8.9e-5
    noise = Noise(model="snr", range_std_m=0.02, reference_reflectivity=0.1, reference_range_m=25.0)
    m = realism.realism_model(Intensity(atmosphere_attenuation=a), Drop(), noise)
    ref = 0.1 * math.exp(-2 * a * 25.0) / 25.0**2
    assert m.noise_ref_snr == pytest.approx(ref, rel=1e-12)
    assert realism.range_noise_factor(m, realism.received_power(m, 25.0, 1.0, 0.1, 0.0)) == pytest.approx(1.0)
    assert realism.range_noise_factor(m, 4.0 * ref) == pytest.approx(0.5)  # 4x the SNR: half the sigma
    # the reference target at 50 m: sqrt(4 exp(2 a 25)) = 2 exp(a 25) = 2 * 1.0022275 = 2.004455
    far = realism.received_power(m, 50.0, 1.0, 0.1, 0.0)
    assert realism.range_noise_factor(m, far) == pytest.approx(2.004455, rel=1e-6)
    assert realism.range_noise_factor(m, 0.0) == realism.MAX_NOISE_FACTOR  # no signal: the cap
    constant = realism.realism_model(Intensity(), Drop(), Noise(range_std_m=0.02))
    assert realism.range_noise_factor(constant, far) == 1.0
    assert realism.realism_model(Intensity(), Drop()).noise_code == realism.NOISE_CONSTANT


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("noise", "reference_reflectivity"), 1.5, "lidars[0].noise.reference_reflectivity"),
        (("noise", "reference_reflectivity"), 0.0, "lidars[0].noise.reference_reflectivity"),
        (("noise", "model"), "gaussian", "lidars[0].noise.model"),
        (("intensity", "model"), "raw", "lidars[0].intensity.model"),
        (("intensity", "atmosphere_attenuation"), -1e-4, "lidars[0].intensity.atmosphere_attenuation"),
        (("noise", "reference_range_m"), -3.0, "lidars[0].noise.reference_range_m"),
    ],
)
def test_bad_realism_spec_values(path: tuple[str, str], value: object, field: str) -> None:
    import copy
    from pathlib import Path

    import yaml

    from tolid_sim.errors import SpecError
    from tolid_sim.spec import load_rig_dict

    root = Path(__file__).resolve().parents[3]
    data = copy.deepcopy(yaml.safe_load((root / "sensors" / "nuscenes.yaml").read_text()))
    data["lidars"][0][path[0]][path[1]] = value
    with pytest.raises(SpecError) as exc:
        load_rig_dict(data, "rig.yaml")
    msg = str(exc.value)
    assert field in msg and "\n" not in msg, msg
