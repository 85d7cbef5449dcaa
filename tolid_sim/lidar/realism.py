"""Sensor realism, vectorised over all returns of a sweep: range noise, intensity, ray drop.

All functions take arrays of one shape (any) and return arrays of that shape; nothing here draws random
numbers except through the ``rng`` passed in, so the same seed gives the same sweep.

Models (parameters from :mod:`tolid_sim.spec`):

- noise: measured range = true range + N(0, ``range_std_m``²), along the ray;
- intensity (``carla``): I = exp(−a·d); (``physical``): I = ρ·|cos θ|·exp(−2a·d), ρ the material
  reflectivity, θ the incidence angle, a the atmospheric attenuation; both in [0, 1] before ``scale``;
- drop (``carla``, CARLA ``sensor.lidar.ray_cast`` semantics): a return is dropped with probability
  ``general_rate``; a survivor with I < ``intensity_limit`` is kept with probability α·I + β,
  α = ``zero_intensity`` / ``intensity_limit``, β = 1 − ``zero_intensity``. I is this sweep's intensity
  in [0, 1]; with ``intensity.model = carla`` that is exactly CARLA's;
- drop (``physical``): received-power SNR = ρ·|cos θ|·exp(−2a·d) / d²; a return survives with
  probability (1 − ``general_rate``) · σ((ln SNR − ln ``snr_threshold``) / ``softness``), σ the logistic.
"""

from __future__ import annotations

import numpy as np

from ..spec import Drop, Intensity


def draw_noise(n: int, std: float, rng: np.random.Generator) -> np.ndarray | None:
    """(n,) float32 range noise N(0, std²) in metres, or None when ``std`` is 0 (nothing drawn)."""
    if std <= 0:
        return None
    # Box-Muller on float32 uniforms (half the cost of the ziggurat here): two normals per pair.
    half = (n + 1) // 2
    u = rng.random((2, half), dtype=np.float32)
    rho = np.sqrt(np.float32(-2.0) * np.log1p(-u[0]))  # 1 - u in (0, 1]: finite
    rho *= np.float32(std)
    theta = u[1] * np.float32(2.0 * np.pi)
    out = np.empty(2 * half, np.float32)
    np.multiply(rho, np.cos(theta), out=out[:half])
    np.multiply(rho, np.sin(theta), out=out[half:])
    return out[:n]


def draw_uniform(n: int, drop: Drop, rng: np.random.Generator) -> np.ndarray | None:
    """(n,) float32 uniforms in [0, 1) for the drop decision, or None for ``model: none``."""
    if drop.model == "none":
        return None
    return rng.random(n, dtype=np.float32)


def _return_power(
    dist: np.ndarray, cos_incidence: np.ndarray, reflectivity: np.ndarray, attenuation: float
) -> np.ndarray:
    """ρ·|cos θ|·exp(−2a·d): the share of the emitted power a surface returns (in [0, 1] up to rounding)."""
    return np.clip(reflectivity, 0.0, 1.0) * np.abs(cos_incidence) * np.exp(-2.0 * attenuation * dist)


def unit_intensity(
    model: Intensity, dist: np.ndarray, cos_incidence: np.ndarray, reflectivity: np.ndarray
) -> np.ndarray:
    """Return intensity in [0, 1] (multiply by ``model.scale`` for the stored value)."""
    a = model.atmosphere_attenuation
    if model.model == "carla":
        out = np.exp(-a * dist)
    else:
        out = _return_power(dist, cos_incidence, reflectivity, a)
    return np.clip(out, 0.0, 1.0)


def snr(
    dist: np.ndarray, cos_incidence: np.ndarray, reflectivity: np.ndarray, attenuation: float
) -> np.ndarray:
    """Relative received power ρ·|cos θ|·exp(−2a·d)/d² of the physical drop model."""
    return _power_and_snr(dist, cos_incidence, reflectivity, attenuation)[1]


def _power_and_snr(
    dist: np.ndarray, cos_incidence: np.ndarray, reflectivity: np.ndarray, attenuation: float
) -> tuple[np.ndarray, np.ndarray]:
    """(return power, SNR) at range max(dist, 1 µm): the SNR is the power over d²."""
    d = np.maximum(dist, 1e-6)
    power = _return_power(d, cos_incidence, reflectivity, attenuation)
    return power, power / (d * d)


def _physical_keep(drop: Drop, snr_value: np.ndarray) -> np.ndarray:
    """(1 − general_rate)·σ((ln SNR − ln threshold) / softness), as 1 / (1 + (threshold / SNR)^(1/softness))
    (the same function without a log and an exp when softness is 1); SNR 0 gives 0."""
    snr_value = np.asarray(snr_value)
    ratio = np.divide(
        drop.snr_threshold,
        snr_value,
        out=np.full(snr_value.shape, np.inf, snr_value.dtype),
        where=snr_value > 0,
    )
    with np.errstate(over="ignore"):  # a ratio overflowing to inf is a sure drop (p = 0), as it should be
        if drop.softness != 1.0:
            ratio = ratio ** (1.0 / drop.softness)
        return (1.0 - drop.general_rate) / (1.0 + ratio)


def keep_probability(
    drop: Drop,
    intensity: np.ndarray,
    dist: np.ndarray,
    cos_incidence: np.ndarray,
    reflectivity: np.ndarray,
    attenuation: float,
) -> np.ndarray:
    """Probability in [0, 1] that each return survives the drop model (1 everywhere for ``none``)."""
    if drop.model == "none":
        return np.ones(np.shape(dist))
    base = 1.0 - drop.general_rate
    if drop.model == "carla":
        alpha = drop.zero_intensity / drop.intensity_limit if drop.intensity_limit > 0 else 0.0
        beta = 1.0 - drop.zero_intensity
        p = np.where(intensity < drop.intensity_limit, np.clip(alpha * intensity + beta, 0.0, 1.0), 1.0)
        return base * p
    return _physical_keep(drop, snr(dist, cos_incidence, reflectivity, attenuation))


def intensity_and_keep(
    model: Intensity, drop: Drop, dist: np.ndarray, cos_incidence: np.ndarray, reflectivity: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """(:func:`unit_intensity`, :func:`keep_probability` or None for ``drop: none``) of returns at ranges
    ``dist`` > 0, sharing the return power when both models are physical (one exp instead of two)."""
    if model.model != "physical" or drop.model != "physical":
        inten = unit_intensity(model, dist, cos_incidence, reflectivity)
        if drop.model == "none":
            return inten, None
        keep = keep_probability(drop, inten, dist, cos_incidence, reflectivity, model.atmosphere_attenuation)
        return inten, keep
    power, snr_value = _power_and_snr(dist, cos_incidence, reflectivity, model.atmosphere_attenuation)
    return np.clip(power, 0.0, 1.0), _physical_keep(drop, snr_value)
