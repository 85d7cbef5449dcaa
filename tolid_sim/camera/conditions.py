"""Camera images under Robo3D's conditions: fog, falling snow and exposure blur applied to rendered frames.

:func:`prepare_camera_effects` is called once per keyframe and draws every random quantity of that frame
(the snowflakes' world positions and sizes, the mount's displacement during the exposure) from the
conditions' own generator, so every camera of the frame sees the same flakes and the same shake;
:meth:`CameraEffects.apply` turns one :class:`~tolid_sim.camera.renderer.CameraFrame` (its ``rgb``,
metric z-``depth``, ``K``, ``T_world_from_cam``) into the (H, W, 3) uint8 image under the conditions.
Only the RGB image changes: ``depth``, ``sim_class`` and ``instance`` stay the ground truth of the
surfaces (no fog, flake or blur in them), as the LiDAR's labels stay those of the surfaces.

Effects, in the order they are applied (all in linear light: the sRGB image is decoded with the IEC
61966-2-1 transfer function, changed, and encoded once, rounding to the nearest level):

1. **fog** (``extinction_per_m`` alpha, the LiDAR's own): Koschmieder's law per pixel,
   ``I = I0 t + A (1 - t)``, ``t = exp(-alpha r)``, with ``r = z |K^-1 (u, v, 1)|`` the distance along the
   pixel's ray; pixels that hit nothing (depth 0) are all airlight. At the meteorological optical range
   MOR = ln(20)/alpha the contrast is 5 % of the clear one (Koschmieder's definition of visibility), the
   same visibility the LiDAR's echoes are attenuated at. MuJoCo's own fog is not used: its law is the
   renderer's (start/end distances in multiples of the model extent, ../shared/reference/realism.md
   "Fog physics"), not Koschmieder's, so it could not give the LiDAR's visibility exactly; the
   depth-based blend does.
2. **snow** (``snowfall_rate_mm_h``, ``terminal_velocity_m_s``): the falling flakes, the same snowfall as
   the LiDAR's (:func:`tolid_sim.lidar.weather.snow_number_density`): Hahner et al.'s volume share ``S /
   (3.6e6 rho_s v)`` (CVPR 2022; Robo3D create/kitti_c/snow/sampling.py ``compute_occupancy``, rho_s 0.1
   g/cm^3) over the mean flake volume of Gunn & Marshall's (1958) exponential diameters, rate ``25.5
   R^-0.48`` /cm at the rain-equivalent rate ``R = (S / (487 rho_s D v))^1.5`` mm/h
   (``snowfall_rate_to_rainfall_rate``, D = 3 mm); diameters exponential, uncapped as the LiDAR's (Robo3D
   redraws above 2 cm, which changes n by under 2 % at heavy). Flakes are sampled uniformly in a ball
   around the ego (world frame), projected with :func:`tolid_sim.geometry.project_points`, and drawn as
   soft discs of their projected size, widened by the lens's defocus (focused at infinity, entrance pupil
   :data:`APERTURE_M`) at constant total opacity, at least one pixel with the opacity of their area,
   occluded per pixel by the scene's depth, streaked vertically by their fall during the exposure
   (:data:`EXPOSURE_S` x terminal velocity) and themselves fogged at their range. The flakes beyond the
   ball are too small to resolve; they act as a medium of extinction ``n (pi/4) <D^2>`` (their geometric
   cross-section per volume) with the flakes' brightness as airlight, over the ray's path outside the ball
   up to :data:`SNOW_DOMAIN_M` (the radius of Hahner's particle domain, sampling.py ``r = 80.0``). Under
   Gunn-Marshall heavier snow has FEWER, larger flakes per cubic metre (about 1150 / 400 / 140 per m^3 at
   Robo3D's light / moderate / heavy settings) and more cross-section (the haze extinction rises with
   severity).
3. **motion_blur** (``translation_std_m`` sigma): the mount's jitter moves the camera during the
   exposure by a displacement drawn as the LiDAR's per-column jitter (N(0, 0.1 sigma) in the ego's x and
   y, N(0, 0.05 sigma) in z, clipped at 3 sigma: Robo3D create/kitti_c/motion_blur/gen_motion_blur.py),
   centred on the nominal pose (the image stays registered with the ground truth on average). Each
   pixel averages the image along the exact path of its own surface point (z from depth, sky fixed) as
   the camera moves through ``s Delta``, s in [-1/2, 1/2]: a depth-aware line blur of length about
   ``f |Delta_perp| / z``; the blur gathers at the receiving pixel's depth (a near object's edge blurs
   into itself, not over the background), and flakes blur with the surface behind them.

The order is that of the light's path: fog acts on the scene behind the flakes (a flake is fogged at its
own, shorter range), the flakes lie in front of everything they cover, and the camera's motion smears
the whole image formed during the exposure, flakes and fog included.

Conditions with nothing to do here: ``wet_ground``, ``incomplete_echo`` and snow on the ground change the
world (:mod:`tolid_sim.conditions.world`: wet road material, dark paint, snow-covered ground colour),
which the renderer draws through MuJoCo; ``beam_missing``, ``crosstalk`` and ``cross_sensor`` are LiDAR
faults. The effects are numpy only (MuJoCo comes in with :mod:`.renderer`, for ``CameraFrame``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import geometry
from ..conditions.registry import ConditionSet
from ..errors import UserError
from ..lidar.weather import snow_number_density
from .renderer import CameraFrame

# --- sRGB transfer (IEC 61966-2-1) ----------------------------------------------------------------


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """sRGB in [0, 1] -> linear (IEC 61966-2-1: v / 12.92 to 0.04045, then ((v + 0.055) / 1.055)^2.4)."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear light -> sRGB in [0, 1] (clipped), the inverse of :func:`srgb_to_linear`."""
    x = np.clip(np.asarray(x), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


_DECODE = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
"""The linear value of every uint8 sRGB level."""


def decode(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 sRGB -> float32 linear light."""
    return _DECODE[rgb]


def encode(lin: np.ndarray) -> np.ndarray:
    """float linear light -> uint8 sRGB, rounded to the nearest level (``encode(decode(x)) == x``)."""
    return np.rint(linear_to_srgb(lin.astype(np.float32)) * 255.0).astype(np.uint8)


# --- figures ----------------------------------------------------------------------------------------

AIRLIGHT_LINEAR = float(srgb_to_linear(216.0 / 255.0))
"""Fog's airlight: neutral grey-white, sRGB 216 (linear ~0.69). Neutral because fog droplets (~1-20 um)
scatter visible light in the Mie regime, independent of wavelength (fog looks white-grey); its level is
the brightness of the scene's default horizon sky (scene/recipe.py ``sky_horizon_rgb`` (200, 215, 235),
mean ~216), the sky a fog bank replaces. Ours."""

SNOW_LINEAR = 0.9
"""A flake's linear brightness: fresh snow's visible albedo ~0.9 (Warren, "Optical properties of snow",
Rev. Geophys. 20(1), 1982), on the scale where a white diffuse surface in full light is 1.0."""

SNOW_DOMAIN_M = 80.0
"""How far the snowfall reaches along a ray: the radius of Hahner's particle domain (sampling.py
``r = 80.0`` m), the snowfall the LiDAR model samples."""

MAX_FLAKES = 200_000
"""Expected flakes drawn per keyframe: the ball's radius is chosen for this count (ours: a budget; the
flakes beyond it are the haze continuum)."""

MAX_BALL_RADIUS_M = 15.0
"""The drawn flakes' ball never exceeds this radius (ours: a 2 mm flake beyond it is below 0.2 px)."""

BALL_CENTRE_HEIGHT_M = 1.5
"""The ball's centre above the ego origin (on the ground): about the cameras' mount height (nuScenes'
cameras sit ~1.5 m up, their calibrated_sensor records). Ours."""

APERTURE_M = 0.003
"""Entrance-pupil diameter of the cameras' lenses (ours: a ~6 mm f/2 automotive lens): a flake at z
is defocused to a circle of ``f_px * APERTURE_M / z`` pixels (lens focused at infinity)."""

MIN_FLAKE_DEPTH_M = 0.1
"""Flakes nearer than this to the lens are not drawn (ours: the camera's housing and hood)."""

MAX_DISC_RADIUS_PX = 24
"""Largest drawn disc radius (pixels); a wider flake is drawn at it (defocus alone reaches it only nearer
than ``f * APERTURE_M / 48`` m, 0.08 m at f = 1266 px, inside :data:`MIN_FLAKE_DEPTH_M`; a 2 cm flake
nearer than ~0.5 m does). Ours: bounds the stencil."""

MAX_STREAK_COPIES = 64
"""A flake's fall streak is drawn as at most this many copies spaced by about its radius. Ours."""

EXPOSURE_S = 0.005
"""Camera exposure time (s) for the flakes' fall streaks (ours: a daylight automotive exposure,
~1-10 ms)."""

JITTER_XY, JITTER_Z, JITTER_CLIP = 0.1, 0.05, 3.0
"""Mount jitter per axis as a fraction of ``translation_std_m`` (x, y: 0.1; z: 0.05) and the clip in
units of it (3): Robo3D create/kitti_c/motion_blur/gen_motion_blur.py, as the LiDAR's per-column jitter
(registry.py, motion_blur)."""

MAX_BLUR_SAMPLES = 48
"""At most this many samples along a pixel's blur path (one per pixel of the longest path, plus one)."""


# --- snowfall ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SnowModel:
    """The snowfall of one severity: flakes per m^3, mean diameter (m) and the haze extinction (1/m)."""

    density_per_m3: float
    mean_diameter_m: float
    haze_per_m: float
    fall_m: float  # how far a flake falls during the exposure

    @classmethod
    def from_params(cls, params: dict[str, float]) -> SnowModel:
        """The LiDAR's snowfall (:func:`tolid_sim.lidar.weather.snow_number_density`: n and Gunn-Marshall's
        rate Lambda), with the haze extinction ``n (pi/4) <D^2>``, ``<D^2> = 2 / Lambda^2``."""
        n, lam = snow_number_density(params)  # one-line UserError for bad params
        fall = float(params["terminal_velocity_m_s"]) * EXPOSURE_S
        return cls(n, 1.0 / lam, n * math.pi / 4.0 * 2.0 / lam**2, fall)

    def ball_radius_m(self) -> float:
        """Radius of the ball whose expected flake count is :data:`MAX_FLAKES` (at most 15 m)."""
        return min(MAX_BALL_RADIUS_M, (MAX_FLAKES / (self.density_per_m3 * 4.0 / 3.0 * math.pi)) ** (1 / 3))

    def sample_diameters(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n,) diameters (m): exponential of the mean diameter, as the LiDAR's flakes."""
        return self.mean_diameter_m * rng.standard_exponential(n)


@dataclass(frozen=True)
class Snowfall:
    """The flakes of one keyframe: ``positions`` (N, 3) world (m), ``diameters`` (N,) m, in the ball of
    ``radius`` about ``centre`` (world); ``model`` gives the haze beyond it and the fall streak."""

    positions: np.ndarray
    diameters: np.ndarray
    centre: np.ndarray
    radius: float
    model: SnowModel


def sample_snowfall(model: SnowModel, centre: np.ndarray, rng: np.random.Generator) -> Snowfall:
    """Flakes uniform in the ball about ``centre`` (world): Poisson count of mean density x volume."""
    R = model.ball_radius_m()
    n = int(rng.poisson(model.density_per_m3 * 4.0 / 3.0 * math.pi * R**3))
    d = rng.normal(size=(n, 3))
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    r = R * rng.uniform(size=n) ** (1.0 / 3.0)
    pos = np.asarray(centre, dtype=np.float64) + d * r[:, None]
    return Snowfall(pos, model.sample_diameters(rng, n), np.asarray(centre, dtype=np.float64), R, model)


# --- the effects ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraEffects:
    """What one keyframe's conditions do to every camera image of it (None fields: not present).

    ``fog_alpha`` extinction (1/m); ``snow`` the keyframe's flakes; ``shake_world`` (3,) the camera's
    displacement during the exposure (m, world frame), traversed from -1/2 to +1/2 of it.
    """

    fog_alpha: float | None = None
    snow: Snowfall | None = None
    shake_world: np.ndarray | None = None
    airlight: float = AIRLIGHT_LINEAR

    def apply(self, frame: CameraFrame) -> np.ndarray:
        """The (H, W, 3) uint8 RGB of ``frame`` under the conditions (depth and labels are unchanged)."""
        return encode(self.apply_linear(frame))

    def apply_linear(self, frame: CameraFrame) -> np.ndarray:
        """As :meth:`apply`, before encoding: (H, W, 3) float32 linear light."""
        rgb, depth = _checked(frame)
        lin = decode(rgb)
        rays, ray_norm = _rays(frame.K, frame.size)
        hit = depth > 0
        rng_m = depth.astype(np.float64) * ray_norm  # distance along the ray; 0 where nothing was hit
        if self.fog_alpha is not None:
            lin = fog(lin, rng_m, hit, self.fog_alpha, self.airlight)
        if self.snow is not None:
            lin = snow_haze(lin, frame, rays, ray_norm, rng_m, hit, self.snow)
            lin = draw_flakes(lin, frame, depth, self.snow, self.fog_alpha, self.airlight)
        if self.shake_world is not None:
            lin = shake_blur(lin, frame, depth, rays, self.shake_world)
        return lin


_RAYS: dict[tuple[bytes, tuple[int, int]], tuple[np.ndarray, np.ndarray]] = {}
RAY_CACHE_CAMERAS = 8
"""The pixel rays of this many cameras (K and size) are kept between frames, ~17 MB each at 1600 x 900."""


def _rays(K: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(2, H, W) float32 x/z and y/z of :func:`geometry.pixel_rays` (z = 1) and (H, W) float32 ray
    lengths ``|K^-1 (u, v, 1)|``, kept for the last :data:`RAY_CACHE_CAMERAS` cameras."""
    key = (np.asarray(K, dtype=np.float64).tobytes(), (int(size[0]), int(size[1])))
    if key not in _RAYS:
        if len(_RAYS) >= RAY_CACHE_CAMERAS:
            _RAYS.pop(next(iter(_RAYS)))
        rays = geometry.pixel_rays(K, size)
        xy = np.ascontiguousarray(np.moveaxis(rays[..., :2], -1, 0), dtype=np.float32)
        _RAYS[key] = (xy, np.linalg.norm(rays, axis=-1).astype(np.float32))
    return _RAYS[key]


def _checked(frame: CameraFrame) -> tuple[np.ndarray, np.ndarray]:
    W, H = frame.size
    if frame.rgb is None or frame.depth is None:
        raise UserError(
            f"camera {frame.name}: conditions that change images need its rgb and depth images; "
            "render both (RigRenderer.render_rig with rgb and depth)"
        )
    if frame.rgb.shape != (H, W, 3) or frame.rgb.dtype != np.uint8 or frame.depth.shape != (H, W):
        raise UserError(
            f"camera {frame.name}: rgb {frame.rgb.shape} {frame.rgb.dtype} / depth {frame.depth.shape} do "
            f"not match its size {W}x{H}; expected (H, W, 3) uint8 and (H, W) metric depth"
        )
    return frame.rgb, frame.depth


def fog(lin: np.ndarray, r: np.ndarray, hit: np.ndarray, alpha: float, airlight: float) -> np.ndarray:
    """Koschmieder: ``lin t + A (1 - t)``, ``t = exp(-alpha r)`` per pixel, t = 0 where nothing was hit."""
    t = np.where(hit, np.exp(-alpha * r), 0.0).astype(np.float32)[..., None]
    return lin * t + np.float32(airlight) * (1.0 - t)


def snow_haze(
    lin: np.ndarray,
    frame: CameraFrame,
    rays: np.ndarray,
    ray_norm: np.ndarray,
    r: np.ndarray,
    hit: np.ndarray,
    snow: Snowfall,
) -> np.ndarray:
    """The unresolved flakes beyond the drawn ball: Koschmieder at the snow's extinction over the part of
    each ray outside the ball, up to the surface or :data:`SNOW_DOMAIN_M`, flakes' brightness as airlight.
    ``rays`` (2, H, W) x/z, y/z and ``ray_norm`` (H, W) as :func:`_rays`; ``r`` (H, W) range (m)."""
    R_wc = frame.T_world_from_cam[:3, :3]
    oc = R_wc.T @ (frame.T_world_from_cam[:3, 3] - snow.centre)  # camera - centre, camera frame
    b = (rays[0] * oc[0] + rays[1] * oc[1] + oc[2]) / ray_norm  # d . (c - o), d the unit ray
    disc = b**2 - (oc @ oc - snow.radius**2)
    root = np.sqrt(np.maximum(disc, 0.0))
    end = np.where(hit, np.minimum(r, SNOW_DOMAIN_M), SNOW_DOMAIN_M)
    inside = np.where(
        disc > 0, np.clip(np.minimum(end, -b + root) - np.maximum(0.0, -b - root), 0, None), 0.0
    )
    path = np.maximum(end - inside, 0.0)
    t = np.exp(-snow.model.haze_per_m * path).astype(np.float32)[..., None]
    return lin * t + np.float32(SNOW_LINEAR) * (1.0 - t)


def draw_flakes(
    lin: np.ndarray,
    frame: CameraFrame,
    depth: np.ndarray,
    snow: Snowfall,
    fog_alpha: float | None = None,
    airlight: float = AIRLIGHT_LINEAR,
) -> np.ndarray:
    """Composite the keyframe's flakes over ``lin`` (see the module docstring, effect 2)."""
    W, H = frame.size
    T_cam_from_world = geometry.invert_transform(frame.T_world_from_cam)
    fall = snow.model.fall_m
    # Streak: each flake is drawn at copies spread over its fall during the exposure (world -z).
    top = geometry.project_points(snow.positions + [0, 0, fall / 2], frame.K, (W, H), T_cam_from_world)
    bot = geometry.project_points(snow.positions - [0, 0, fall / 2], frame.K, (W, H), T_cam_from_world)
    f = 0.5 * (frame.K[0, 0] + frame.K[1, 1])
    z = 0.5 * (top.depth + bot.depth)
    margin = MAX_DISC_RADIUS_PX + 1
    keep = (z > MIN_FLAKE_DEPTH_M) & (top.depth > MIN_FLAKE_DEPTH_M) & (bot.depth > MIN_FLAKE_DEPTH_M)
    uv_t, uv_b = top.uv, bot.uv
    for uv in (uv_t, uv_b):
        keep &= (uv[:, 0] > -margin) & (uv[:, 0] < W - 1 + margin) & (uv[:, 1] > -margin)
        keep &= uv[:, 1] < H - 1 + margin
    if not keep.any():
        return lin
    uv_t, uv_b, z, D = uv_t[keep], uv_b[keep], z[keep], snow.diameters[keep]
    p_cam = geometry.transform_points(T_cam_from_world, snow.positions[keep])
    rng_f = np.linalg.norm(p_cam, axis=1)
    rho_g = f * D / (2 * z)  # geometric radius (px)
    rho = np.minimum(np.hypot(rho_g, f * APERTURE_M / (2 * z)), MAX_DISC_RADIUS_PX)
    opacity = np.minimum(1.0, rho_g**2 / np.maximum(rho, 1e-12) ** 2)  # defocus spreads, keeps the area
    colour = np.full(z.shape, SNOW_LINEAR)
    if fog_alpha is not None:
        tf = np.exp(-fog_alpha * rng_f)
        colour = colour * tf + airlight * (1 - tf)
    streak = np.linalg.norm(uv_b - uv_t, axis=1)
    copies = np.clip(np.ceil(streak / np.maximum(rho, 0.5)), 1, MAX_STREAK_COPIES).astype(np.int64)
    idx = np.repeat(np.arange(len(z)), copies)
    frac = (np.arange(len(idx)) - np.repeat(np.cumsum(copies) - copies, copies) + 0.5) / copies[idx]
    centres = uv_t[idx] + (uv_b[idx] - uv_t[idx]) * frac[:, None]
    share = 1.0 / copies[idx]  # each copy carries its share of the flake's exposure
    rho_i, rho_g_i, op_i, z_i, col_i = rho[idx], rho_g[idx], opacity[idx], z[idx], colour[idx]

    npix = W * H
    log_t = np.zeros(npix)
    wsum = np.zeros(npix)
    csum = np.zeros(npix)
    dflat = depth.reshape(-1)
    small = rho_i < 0.5
    # sub-pixel footprints: one pixel, the opacity of the flake's area (pi rho_g^2 pixels)
    groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    if small.any():
        pix = np.floor(centres[small] + 0.5).astype(np.int64)
        a = np.minimum(math.pi * rho_g_i[small] ** 2, 1.0) * share[small]
        groups.append((pix, a, np.flatnonzero(small)))
    big = np.flatnonzero(~small)
    if big.size:
        k_of = np.ceil(rho_i[big] + 0.5).astype(np.int64)
        for k in np.unique(k_of):
            sel = big[k_of == k]
            off = np.arange(-k, k + 1)
            ox, oy = np.meshgrid(off, off)
            ox, oy = ox.reshape(-1), oy.reshape(-1)
            base = np.floor(centres[sel] + 0.5).astype(np.int64)
            px = base[:, None, 0] + ox[None]
            py = base[:, None, 1] + oy[None]
            dist = np.hypot(px - centres[sel, None, 0], py - centres[sel, None, 1])
            cover = np.clip(rho_i[sel, None] + 0.5 - dist, 0.0, 1.0)
            a = cover * op_i[sel, None] * share[sel, None]
            pix = np.stack([px.reshape(-1), py.reshape(-1)], axis=1)
            groups.append((pix, a.reshape(-1), np.repeat(sel, ox.size)))
    for pix, a, which in groups:
        ok = (pix[:, 0] >= 0) & (pix[:, 0] < W) & (pix[:, 1] >= 0) & (pix[:, 1] < H) & (a > 0)
        flat = pix[ok, 1] * W + pix[ok, 0]
        a, which = a[ok], which[ok]
        surf = dflat[flat]
        vis = (surf <= 0) | (z_i[which] < surf)  # in front of the scene's surface at that pixel
        flat, a, which = flat[vis], np.minimum(a[vis], 0.999), which[vis]
        log_t += np.bincount(flat, np.log1p(-a), npix)
        wsum += np.bincount(flat, a, npix)
        csum += np.bincount(flat, a * col_i[which], npix)
    touched = wsum > 0
    if not touched.any():
        return lin
    out = lin.reshape(-1, 3).copy()
    t = np.exp(log_t[touched])[:, None]
    c = (csum[touched] / wsum[touched])[:, None]
    out[touched] = (out[touched] * t + c * (1.0 - t)).astype(np.float32)
    return out.reshape(H, W, 3)


def shake_blur(
    lin: np.ndarray, frame: CameraFrame, depth: np.ndarray, rays: np.ndarray, shake_world: np.ndarray
) -> np.ndarray:
    """Average of the image along each surface point's path as the camera moves by ``s Delta``,
    s uniform in [-1/2, 1/2] (module docstring, effect 3); pixels with no surface do not move.
    ``rays`` (2, H, W) x/z, y/z as :func:`_rays`; ``shake_world`` (3,) m, world frame."""
    W, H = frame.size
    delta = frame.T_world_from_cam[:3, :3].T @ np.asarray(shake_world, dtype=np.float64)  # camera frame
    idx = np.flatnonzero(depth.reshape(-1) > 0)  # the pixels that move
    if not np.any(delta) or idx.size == 0:
        return lin
    K = frame.K
    z = depth.reshape(-1)[idx].astype(np.float64)
    X = rays[0].reshape(-1)[idx] * z  # the surface point of every such pixel, camera frame
    Y = rays[1].reshape(-1)[idx] * z

    def at(s: float) -> tuple[np.ndarray, np.ndarray]:
        x, y, zz = X - s * delta[0], Y - s * delta[1], z - s * delta[2]
        return (K[0, 0] * x + K[0, 1] * y) / zz + K[0, 2], K[1, 1] * y / zz + K[1, 2]

    ua, va = at(-0.5)
    ub, vb = at(0.5)
    length = float(np.max(np.hypot(ub - ua, vb - va)))
    n = int(np.clip(math.ceil(length) + 1, 1, MAX_BLUR_SAMPLES))
    flat = lin.reshape(-1, 3)
    acc = np.zeros((idx.size, 3), np.float32)
    du, dv = (ub - ua).astype(np.float32), (vb - va).astype(np.float32)
    ua, va = ua.astype(np.float32), va.astype(np.float32)
    for i in range(n):
        s = np.float32((i + 0.5) / n)  # the path is a straight line to first order in Delta
        acc += _bilinear(flat, ua + du * s, va + dv * s, W, H)
    out = flat.copy()
    out[idx] = acc / np.float32(n)
    return out.reshape(H, W, 3)


def _bilinear(flat: np.ndarray, u: np.ndarray, v: np.ndarray, W: int, H: int) -> np.ndarray:
    """(N, 3) bilinear samples of the image ``flat`` (H*W, 3) at pixel coordinates (u, v) (N,), edges
    clamped."""
    u = np.clip(u, 0, W - 1)
    v = np.clip(v, 0, H - 1)
    x0 = np.minimum(u.astype(np.int64), max(W - 2, 0))
    y0 = np.minimum(v.astype(np.int64), max(H - 2, 0))
    fx = (u - x0.astype(np.float32))[:, None]
    fy = (v - y0.astype(np.float32))[:, None]
    i = y0 * W + x0
    dx, dy = int(W > 1), W * int(H > 1)
    a, b = flat[i], flat[i + dx]
    top = a + (b - a) * fx
    a, b = flat[i + dy], flat[i + dy + dx]
    bot = a + (b - a) * fx
    return top + (bot - top) * fy


def draw_shake(params: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    """(3,) the mount's displacement during one exposure, ego frame (m): N(0, 0.1 sigma) in x and y,
    N(0, 0.05 sigma) in z, clipped at 3 sigma (Robo3D gen_motion_blur.py)."""
    sigma = float(params["translation_std_m"])
    if not sigma >= 0:
        raise UserError(f"motion_blur: translation_std_m {sigma} must be >= 0")
    d = rng.normal(size=3) * sigma * np.array([JITTER_XY, JITTER_XY, JITTER_Z])
    return np.clip(d, -JITTER_CLIP * sigma, JITTER_CLIP * sigma)


def prepare_camera_effects(
    conditions: ConditionSet, T_world_from_ego: np.ndarray, rng: np.random.Generator
) -> CameraEffects | None:
    """The camera effects of one keyframe (None when no condition changes images), drawing its flakes
    (world frame, around ``T_world_from_ego``) and shake from ``rng``, in that order."""
    fog_p, snow_p, blur_p = conditions.get("fog"), conditions.get("snow"), conditions.get("motion_blur")
    if fog_p is None and snow_p is None and blur_p is None:
        return None
    T = np.asarray(T_world_from_ego, dtype=np.float64)
    snow = None
    if snow_p is not None:
        centre = geometry.transform_points(T, np.array([[0.0, 0.0, BALL_CENTRE_HEIGHT_M]]))[0]
        snow = sample_snowfall(SnowModel.from_params(snow_p), centre, rng)
    shake = None if blur_p is None else T[:3, :3] @ draw_shake(blur_p, rng)
    alpha = None if fog_p is None else float(fog_p["extinction_per_m"])
    return CameraEffects(fog_alpha=alpha, snow=snow, shake_world=shake)
