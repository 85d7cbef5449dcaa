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
   into itself, not over the background), and flakes blur with the surface behind them. The average is
   that of the bilinear image along the path: exact (a 3 x 3 stencil, :func:`shake_blur`) for paths
   within 2 px in x and in y (most of a frame's at the presets' shakes; a 2-3 sigma shake puts up to
   about half of the surface pixels of the urban frames beyond), and longer paths are sampled every half
   pixel of their own length.

The order is that of the light's path: fog acts on the scene behind the flakes (a flake is fogged at its
own, shorter range), the flakes lie in front of everything they cover, and the camera's motion smears
the whole image formed during the exposure, flakes and fog included.

Cost: the image is held as three float32 channel planes and every effect works on blocks of
:data:`BLOCK_ROWS` rows (cache-sized, no image-sized temporaries); the blur's exact stencil replaces
sampling for paths within 2 px, and a longer path is sampled by its own length (the first version
sampled every pixel at the count of the frame's longest path); the flakes behind the camera are culled
before projection and every stamp is accumulated on one padded canvas. Measured 2026-12-24 side by side
with the first version (interleaved, min of 2 runs, one core per image, the shared 2-core machine under
a load of 3-4; :meth:`CameraEffects.apply` with sRGB decode and encode, on the six nuScenes cameras of
urban at 1600 x 900, two draws each), median per image, old / new: fog 56-59 / 31-38 ms (1.6-1.7x),
snow 440-490 / 72-99 ms (5-6x), motion blur 580-770 / 65-94 ms (8-9x; 250 ms at most, for a shake that
blurs most of the near road beyond 2 px). The draws are unchanged; fog and snow images differ from the
first version's by at most one sRGB level; blurred ones by up to ~0.015 (linear light) where a path is
longer than 2 px, as far as either version's sampling is from the exact mean (both measured against
2000 samples per path).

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
from ..conditions.faults import vibration_jitter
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
    """(H, W, 3) float linear light -> C-contiguous uint8 sRGB, rounded to the nearest level
    (``encode(decode(x)) == x``): the float32 arithmetic of :func:`linear_to_srgb`, in place on blocks of
    :data:`BLOCK_ROWS` rows (the same levels)."""
    lin = np.asarray(lin)
    out = np.empty(lin.shape, np.uint8)
    for rows in _blocks(lin.shape[0]):
        x = np.clip(lin[rows], 0.0, 1.0, dtype=np.float32)
        y = np.power(x, np.float32(1.0 / 2.4))
        y *= np.float32(1.055)
        y -= np.float32(0.055)
        np.multiply(x, np.float32(12.92), out=y, where=x <= np.float32(0.0031308))
        y *= np.float32(255.0)
        out[rows] = np.rint(y, out=y)
    return out


BLOCK_ROWS = 16
"""The effects work on blocks of this many image rows (ours: ~0.3 MB per float32 channel block at 1600 px,
cache-resident, and no image-sized temporaries to allocate and fault in)."""


def _blocks(H: int) -> list[slice]:
    """The row blocks of an image of H rows."""
    return [slice(r0, min(r0 + BLOCK_ROWS, H)) for r0 in range(0, H, BLOCK_ROWS)]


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

MAX_BLUR_SAMPLES = 96
"""At most this many samples along a pixel's blur path longer than 2 px (:data:`SAMPLES_PER_PX` per pixel
of its own length, plus one: every path up to 47 px is sampled at least every half pixel)."""

SAMPLES_PER_PX = 2.0
"""Samples per pixel of a long blur path (ours: at half-pixel spacing the mean of the bilinear image along
the path is within ~0.015 of its exact value (linear light, 1 = white) on the nuScenes urban frames, as
the first version's sampling was; at one per pixel, up to ~0.02)."""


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
        """As :meth:`apply`, before encoding: (H, W, 3) float32 linear light (a view of channel planes)."""
        rgb, depth = _checked(frame)
        img = _DECODE[np.ascontiguousarray(rgb.transpose(2, 0, 1))]  # (3, H, W) C-contiguous planes
        rays, ray_norm = _rays(frame.K, frame.size)
        if self.fog_alpha is not None or self.snow is not None:
            oc = None if self.snow is None else _camera_from_centre(frame, self.snow)
            for rows in _blocks(depth.shape[0]):
                hit = depth[rows] > 0
                rng_m = depth[rows] * ray_norm[rows]  # distance along the ray (m); 0 where nothing was hit
                if self.fog_alpha is not None:
                    _blend(img[:, rows], _fog_transmission(rng_m, hit, self.fog_alpha), self.airlight)
                if self.snow is not None and oc is not None:
                    t = _haze_transmission(rays[:, rows], ray_norm[rows], rng_m, hit, oc, self.snow)
                    _blend(img[:, rows], t, SNOW_LINEAR)
            if self.snow is not None:
                _draw_flakes(img, frame, depth, self.snow, self.fog_alpha, self.airlight)
        if self.shake_world is not None:
            img = _shake_blur(img, frame, depth, rays, self.shake_world)
        return np.moveaxis(img, 0, -1)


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
    """The frame's (H, W, 3) uint8 rgb and (H, W) float32 depth, or a UserError naming what is wrong."""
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
    return frame.rgb, np.asarray(frame.depth, dtype=np.float32)


def _planes(lin: np.ndarray) -> np.ndarray:
    """A new (3, H, W) float32 C-contiguous copy of the (H, W, 3) image ``lin``."""
    return np.array(np.moveaxis(np.asarray(lin), -1, 0), dtype=np.float32, order="C")


def _blend(img: np.ndarray, t: np.ndarray, light: float) -> None:
    """In place on (3, ...) ``img``: ``img t + light (1 - t)`` with (...) float32 transmission ``t``."""
    img *= t
    img += np.float32(light) * (np.float32(1.0) - t)


def _fog_transmission(r: np.ndarray, hit: np.ndarray, alpha: float) -> np.ndarray:
    """float32 ``exp(-alpha r)`` of the ranges ``r`` (m), 0 where nothing was ``hit``."""
    t = np.exp(np.float32(-alpha) * r.astype(np.float32, copy=False))
    t[~hit] = 0.0
    return t


def fog(lin: np.ndarray, r: np.ndarray, hit: np.ndarray, alpha: float, airlight: float) -> np.ndarray:
    """Koschmieder: ``lin t + A (1 - t)``, ``t = exp(-alpha r)`` per pixel, t = 0 where nothing was hit.
    ``lin`` (H, W, 3) linear light, ``r`` (H, W) range along the ray (m); a new (H, W, 3) float32 image."""
    img = _planes(lin)
    _blend(img, _fog_transmission(np.asarray(r), np.asarray(hit), alpha), airlight)
    return np.moveaxis(img, 0, -1)


def _camera_from_centre(frame: CameraFrame, snow: Snowfall) -> np.ndarray:
    """(3,) float64 the camera's position relative to the ball's centre, camera frame (m)."""
    R_wc = frame.T_world_from_cam[:3, :3]
    return np.asarray(R_wc.T @ (frame.T_world_from_cam[:3, 3] - snow.centre), dtype=np.float64)


def _haze_transmission(
    rays: np.ndarray, ray_norm: np.ndarray, r: np.ndarray, hit: np.ndarray, oc: np.ndarray, snow: Snowfall
) -> np.ndarray:
    """float32 transmission of the unresolved flakes along each ray (see :func:`snow_haze`): ``rays``
    (2, ...) x/z and y/z, ``ray_norm``, ``r`` (m) and ``hit`` (...), ``oc`` as :func:`_camera_from_centre`."""
    f32 = np.float32
    b = rays[0] * f32(oc[0])
    b += rays[1] * f32(oc[1])
    b += f32(oc[2])
    b /= ray_norm  # d . (c - o), d the unit ray
    disc = b * b
    disc -= f32(float(oc @ oc) - snow.radius**2)
    meets = disc > 0
    root = np.sqrt(np.maximum(disc, 0.0, out=disc), out=disc)
    end = np.minimum(r.astype(np.float32, copy=False), f32(SNOW_DOMAIN_M))
    end[~hit] = SNOW_DOMAIN_M
    # the part of [0, end] inside the ball, [max(0, -b - root), min(end, -b + root)], where the ray meets it
    far = np.subtract(root, b)
    np.minimum(far, end, out=far)
    near = np.negative(b, out=b)
    near -= root
    np.maximum(near, 0.0, out=near)
    far -= near
    np.maximum(far, 0.0, out=far)
    far[~meets] = 0.0
    end -= far  # the path outside the ball
    np.maximum(end, 0.0, out=end)
    end *= f32(-snow.model.haze_per_m)
    return np.exp(end, out=end)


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
    ``rays`` (2, H, W) x/z, y/z and ``ray_norm`` (H, W) as :func:`_rays`; ``r`` (H, W) range (m). A new
    (H, W, 3) float32 image."""
    img = _planes(lin)
    oc = _camera_from_centre(frame, snow)
    _blend(img, _haze_transmission(rays, ray_norm, np.asarray(r), np.asarray(hit), oc, snow), SNOW_LINEAR)
    return np.moveaxis(img, 0, -1)


def draw_flakes(
    lin: np.ndarray,
    frame: CameraFrame,
    depth: np.ndarray,
    snow: Snowfall,
    fog_alpha: float | None = None,
    airlight: float = AIRLIGHT_LINEAR,
) -> np.ndarray:
    """Composite the keyframe's flakes over ``lin`` (see the module docstring, effect 2): a new (H, W, 3)
    float32 image; ``depth`` (H, W) the scene's z-depth (m), 0 where nothing was hit."""
    img = _planes(lin)
    _draw_flakes(img, frame, np.asarray(depth, dtype=np.float32), snow, fog_alpha, airlight)
    return np.moveaxis(img, 0, -1)


_STENCILS: dict[int, tuple[np.ndarray, np.ndarray]] = {}
STAMP_CHUNK = 1 << 16
"""Disc pixels drawn per vectorised step (ours: keeps the step's arrays cache-sized)."""


def _stencil(k: int) -> tuple[np.ndarray, np.ndarray]:
    """(M,) int64 column and row offsets of the (2k + 1)^2 square about a disc's nearest pixel that a disc
    of radius + 1/2 <= k can reach from a centre within half a pixel of that pixel (the corners it cannot
    reach would get a coverage of 0)."""
    if k not in _STENCILS:
        off = np.arange(-k, k + 1)
        ox, oy = (g.reshape(-1) for g in np.meshgrid(off, off))
        gap = np.hypot(np.maximum(np.abs(ox) - 0.5, 0.0), np.maximum(np.abs(oy) - 0.5, 0.0))
        _STENCILS[k] = (ox[gap < k], oy[gap < k])
    return _STENCILS[k]


def _draw_flakes(
    img: np.ndarray,
    frame: CameraFrame,
    depth: np.ndarray,
    snow: Snowfall,
    fog_alpha: float | None,
    airlight: float,
) -> None:
    """:func:`draw_flakes` in place on the (3, H, W) float32 ``img``."""
    W, H = frame.size
    T_cam_from_world = geometry.invert_transform(frame.T_world_from_cam)
    fall = snow.model.fall_m
    # Streak: each flake is drawn at copies spread over its fall during the exposure (world -z), from its
    # top to its bottom: its camera-frame position -/+ half the fall, rotated into the camera frame.
    R, tr = T_cam_from_world[:3, :3], T_cam_from_world[:3, 3]
    half = R @ np.array([0.0, 0.0, fall / 2])
    pos = snow.positions
    # (transform_points written out per coordinate: the flakes behind the camera are culled on z first)
    z = pos[:, 0] * R[2, 0] + pos[:, 1] * R[2, 1] + pos[:, 2] * R[2, 2] + tr[2]
    keep = np.flatnonzero(
        (z > MIN_FLAKE_DEPTH_M) & (z + half[2] > MIN_FLAKE_DEPTH_M) & (z - half[2] > MIN_FLAKE_DEPTH_M)
    )
    pk = pos[keep]
    p_cam = np.stack([pk @ R[0] + tr[0], pk @ R[1] + tr[1], z[keep]], axis=1)
    uv_t = geometry.project_points(p_cam + half, frame.K, (W, H)).uv
    uv_b = geometry.project_points(p_cam - half, frame.K, (W, H)).uv
    margin = MAX_DISC_RADIUS_PX + 1
    inside = np.ones(len(keep), bool)
    for uv in (uv_t, uv_b):
        inside &= (uv[:, 0] > -margin) & (uv[:, 0] < W - 1 + margin) & (uv[:, 1] > -margin)
        inside &= uv[:, 1] < H - 1 + margin
    if not inside.any():
        return
    uv_t, uv_b, p_cam, keep = uv_t[inside], uv_b[inside], p_cam[inside], keep[inside]
    z, D = p_cam[:, 2], snow.diameters[keep]
    f = 0.5 * (frame.K[0, 0] + frame.K[1, 1])
    rho_g = f * D / (2 * z)  # geometric radius (px)
    rho = np.minimum(np.hypot(rho_g, f * APERTURE_M / (2 * z)), MAX_DISC_RADIUS_PX)
    opacity = np.minimum(1.0, rho_g**2 / np.maximum(rho, 1e-12) ** 2)  # defocus spreads, keeps the area
    colour = None
    if fog_alpha is not None:
        tf = np.exp(-fog_alpha * np.linalg.norm(p_cam, axis=1))  # fogged at the flake's own range
        colour = SNOW_LINEAR * tf + airlight * (1 - tf)
    streak = np.linalg.norm(uv_b - uv_t, axis=1)
    copies = np.clip(np.ceil(streak / np.maximum(rho, 0.5)), 1, MAX_STREAK_COPIES).astype(np.int64)
    idx = np.repeat(np.arange(len(z)), copies)
    frac = (np.arange(len(idx)) - np.repeat(np.cumsum(copies) - copies, copies) + 0.5) / copies[idx]
    centres = uv_t[idx] + (uv_b[idx] - uv_t[idx]) * frac[:, None]
    share = 1.0 / copies[idx]  # each copy carries its share of the flake's exposure
    rho_i = rho[idx]
    z_i = z[idx].astype(np.float32)
    col_i = None if colour is None else colour[idx]
    # Sub-pixel footprints: one pixel, the opacity of the flake's area (pi rho_g^2 pixels); wider ones
    # cover each pixel of their disc by rho + 1/2 - (distance to the centre), clipped to [0, 1].
    small = rho_i < 0.5
    area_a = np.minimum(math.pi * rho_g[idx] ** 2, 1.0) * share
    disc_a = opacity[idx] * share

    # The flakes are accumulated on a canvas padded by the farthest a stamp reaches outside the image (a
    # centre up to `margin` px outside it, a disc of up to `margin` px), so no stamp is clipped; the
    # canvas is cropped to the image at the end.
    pad = 2 * margin
    Wp, Hp = W + 2 * pad, H + 2 * pad
    depth_p = np.zeros(Hp * Wp, np.float32)  # 0 outside the image: nothing there occludes
    depth_p.reshape(Hp, Wp)[pad : pad + H, pad : pad + W] = depth
    log_t = np.zeros(Hp * Wp)  # sum of log(1 - a) per pixel
    wsum = csum = None
    if col_i is not None:
        wsum, csum = np.zeros(Hp * Wp), np.zeros(Hp * Wp)
    base = np.floor(centres + 0.5).astype(np.int64)
    base_flat = (base[:, 1] + pad) * Wp + base[:, 0] + pad
    centre_in = (centres - base).astype(np.float32)  # the centre within its nearest pixel
    k_of = np.where(small, 0, np.ceil(rho_i + 0.5)).astype(np.int64)
    for k in np.unique(k_of):
        group = np.flatnonzero(k_of == k)
        ox, oy = _stencil(int(k)) if k else (np.zeros(1, np.int64), np.zeros(1, np.int64))
        step = max(1, STAMP_CHUNK // ox.size)
        for s in range(0, group.size, step):
            sel = group[s : s + step]
            if k == 0:  # one pixel, the flake's area
                a = area_a[sel].astype(np.float32)[:, None]
            else:
                dx = ox.astype(np.float32)[None] - centre_in[sel, :1]
                dy = oy.astype(np.float32)[None] - centre_in[sel, 1:]
                dx *= dx
                dy *= dy
                dx += dy
                a = np.subtract((rho_i[sel] + 0.5).astype(np.float32)[:, None], np.sqrt(dx, out=dx), out=dx)
                np.clip(a, 0.0, 1.0, out=a)
                a *= disc_a[sel].astype(np.float32)[:, None]
            flat = (base_flat[sel, None] + (oy * Wp + ox)[None]).reshape(-1)
            a = a.reshape(-1)
            surf = depth_p[flat]
            # drawn only in front of the scene's surface at that pixel (a zero opacity adds nothing)
            a[(surf > 0) & (surf <= np.repeat(z_i[sel], ox.size))] = 0.0
            np.minimum(a, np.float32(0.999), out=a)
            a64 = a.astype(np.float64)
            np.add.at(log_t, flat, np.log1p(-a64))
            if wsum is not None and csum is not None and col_i is not None:
                np.add.at(wsum, flat, a64)
                np.add.at(csum, flat, a64 * np.repeat(col_i[sel], ox.size))
    log_t = log_t.reshape(Hp, Wp)[pad : pad + H, pad : pad + W]
    if wsum is not None and csum is not None:
        wsum = wsum.reshape(Hp, Wp)[pad : pad + H, pad : pad + W]
        csum = csum.reshape(Hp, Wp)[pad : pad + H, pad : pad + W]
    for rows in _blocks(H):
        t = np.exp(log_t[rows]).astype(np.float32)
        if wsum is None or csum is None:
            c: float | np.ndarray = SNOW_LINEAR  # every flake's colour
        else:
            w = wsum[rows]
            c = np.divide(csum[rows], w, out=np.zeros(w.shape), where=w > 0).astype(np.float32)
        block = img[:, rows]
        block *= t
        block += (np.float32(1.0) - t) * c


# --- motion blur ------------------------------------------------------------------------------------

PATH_CHUNK = 1 << 14
"""Pixels whose long paths are sampled per vectorised step (ours: keeps the step's arrays cache-sized)."""


def shake_blur(
    lin: np.ndarray, frame: CameraFrame, depth: np.ndarray, rays: np.ndarray, shake_world: np.ndarray
) -> np.ndarray:
    """Average of the image along each surface point's path as the camera moves by ``s Delta``,
    s uniform in [-1/2, 1/2] (module docstring, effect 3); pixels with no surface do not move.
    ``lin`` (H, W, 3) linear light; ``rays`` (2, H, W) x/z, y/z as :func:`_rays`; ``shake_world`` (3,) m,
    world frame. A new (H, W, 3) float32 image.

    A pixel's path runs from ``p - d/2`` to ``p + d/2``, ``d = z [K00 (x dz - dx) + K01 (y dz - dy),
    K11 (y dz - dy)] / (z^2 - dz^2/4)`` the image motion of its surface point (ray (x, y, 1), depth z) over
    the exposure, exact in Delta (the path's midpoint is ``p`` to second order, ``|d| dz / 4z``). When
    ``|d_x|, |d_y| <= 2`` px each half of the path stays in one cell of the bilinear image, and the mean of
    the bilinear image along it is exactly a 3 x 3 stencil: centre ``1 - (a + b)/4 + ab/12``, the two
    horizontal neighbours ``a/8 - ab/24`` each, the vertical ones ``b/8 - ab/24``, the diagonal pair along
    ``d`` ``ab/24`` each (``a = |d_x|``, ``b = |d_y|``). Longer paths average the bilinear image at
    ``ceil(2 |d|) + 1`` points (:data:`SAMPLES_PER_PX`, at most :data:`MAX_BLUR_SAMPLES`) evenly spaced
    along their own length."""
    img = _shake_blur(_planes(lin), frame, np.asarray(depth, dtype=np.float32), rays, shake_world)
    return np.moveaxis(img, 0, -1)


def _shake_blur(
    src: np.ndarray, frame: CameraFrame, depth: np.ndarray, rays: np.ndarray, shake_world: np.ndarray
) -> np.ndarray:
    """:func:`shake_blur` of the (3, H, W) float32 ``src`` (its stencil and sampling): a new (3, H, W)
    image, or ``src`` itself when nothing moves."""
    W, H = frame.size
    delta = frame.T_world_from_cam[:3, :3].T @ np.asarray(shake_world, dtype=np.float64)  # camera frame
    if not np.any(delta) or not np.any(depth > 0):
        return src
    K = frame.K
    f32 = np.float32
    cu = f32(K[0, 0] * delta[2]), f32(K[0, 1] * delta[2]), f32(K[0, 0] * delta[0] + K[0, 1] * delta[1])
    cv = f32(K[1, 1] * delta[2]), f32(K[1, 1] * delta[1])
    dz2 = f32(delta[2] ** 2 / 4)
    out = np.empty_like(src)
    P = np.empty((3, BLOCK_ROWS + 2, W + 2), np.float32)  # one block of rows with its clamped border
    tmp = np.empty((3, BLOCK_ROWS, W), np.float32)
    tmp2 = np.empty((3, BLOCK_ROWS, W), np.float32)
    long_at: list[np.ndarray] = []
    long_d: list[np.ndarray] = []
    for rows in _blocks(H):
        z = depth[rows]
        moving = z > 0
        if not moving.any():
            out[:, rows] = src[:, rows]
            continue
        scale = np.zeros(z.shape, np.float32)
        np.divide(z, z * z - dz2, out=scale, where=moving)
        du = rays[0, rows] * cu[0]
        du += rays[1, rows] * cu[1]
        du -= cu[2]
        du *= scale
        dv = rays[1, rows] * cv[0]
        dv -= cv[1]
        dv *= scale
        a, b = np.abs(du), np.abs(dv)
        long = (a > 2) | (b > 2)
        if long.any():  # sampled below; the stencil leaves them as they are meanwhile
            at = np.flatnonzero(long)
            long_at.append(at + rows.start * W)
            long_d.append(np.stack([du.reshape(-1)[at], dv.reshape(-1)[at]]))
            a[long] = 0.0
            b[long] = 0.0
        _stencil_block(src, out, rows, a, b, du * dv > 0, P, tmp, tmp2)
    if long_at:
        at = np.concatenate(long_at)
        d = np.concatenate(long_d, axis=1)
        flat_out = out.reshape(3, -1)
        for s in range(0, at.size, PATH_CHUNK):
            sl = slice(s, s + PATH_CHUNK)
            mean = _path_mean(src, frame, depth, rays, delta, at[sl], d[0, sl], d[1, sl])
            for c in range(3):
                flat_out[c, at[sl]] = mean[c]
    return out


def _stencil_block(
    src: np.ndarray,
    out: np.ndarray,
    rows: slice,
    a: np.ndarray,
    b: np.ndarray,
    pos: np.ndarray,
    P: np.ndarray,
    tmp: np.ndarray,
    tmp2: np.ndarray,
) -> None:
    """``out[:, rows]`` = the 3 x 3 stencil of :func:`_shake_blur` on ``src`` (3, H, W) for paths of
    ``a`` = |d_x|, ``b`` = |d_y| px ((n, W) for the n rows; 0: the pixel is copied), ``pos`` where
    d_x d_y > 0. Edges are clamped (the bilinear image's edge). ``P``, ``tmp``, ``tmp2``: work buffers of
    (3, BLOCK_ROWS + 2, W + 2) and (3, BLOCK_ROWS, W)."""
    _, H, W = src.shape
    r0, r1 = rows.start, rows.stop
    n = r1 - r0
    f32 = np.float32
    ab = a * b
    wd = ab * f32(1 / 24)
    wx = a * f32(1 / 8)
    wx -= wd
    wy = b * f32(1 / 8)
    wy -= wd
    w0 = wx + wy
    w0 += wd
    w0 *= f32(-2)
    w0 += f32(1)
    Pm, t, t2 = P[:, : n + 2], tmp[:, :n], tmp2[:, :n]
    Pm[:, 1 : n + 1, 1 : W + 1] = src[:, rows]
    Pm[:, 0, 1 : W + 1] = src[:, max(r0 - 1, 0)]
    Pm[:, n + 1, 1 : W + 1] = src[:, min(r1, H - 1)]
    Pm[:, :, 0] = Pm[:, :, 1]
    Pm[:, :, W + 1] = Pm[:, :, W]
    o = out[:, rows]
    np.multiply(Pm[:, 1:-1, 1:-1], w0, out=o)
    np.add(Pm[:, 1:-1, :-2], Pm[:, 1:-1, 2:], out=t)
    t *= wx
    o += t
    np.add(Pm[:, :-2, 1:-1], Pm[:, 2:, 1:-1], out=t)
    t *= wy
    o += t
    if wd.any():  # the diagonal pair along d: (+1, +1) and (-1, -1) when d_x d_y > 0, else the other
        np.copyto(t, Pm[:, 2:, :-2])
        np.copyto(t, Pm[:, 2:, 2:], where=pos)
        np.copyto(t2, Pm[:, :-2, 2:])
        np.copyto(t2, Pm[:, :-2, :-2], where=pos)
        t += t2
        t *= wd
        o += t


def _path_mean(
    src: np.ndarray,
    frame: CameraFrame,
    depth: np.ndarray,
    rays: np.ndarray,
    delta: np.ndarray,
    at: np.ndarray,
    du: np.ndarray,
    dv: np.ndarray,
) -> np.ndarray:
    """(3, N) mean of the bilinear image ``src`` (3, H, W) along the paths ``du``, ``dv`` (N,) px of the
    pixels at flat indices ``at``, at ``ceil(SAMPLES_PER_PX |d|) + 1`` points each (at most
    :data:`MAX_BLUR_SAMPLES`)."""
    W, H = frame.size
    K = frame.K
    n = np.clip(np.ceil(SAMPLES_PER_PX * np.hypot(du, dv)) + 1, 1, MAX_BLUR_SAMPLES).astype(np.int64)
    order = np.argsort(-n, kind="stable")  # the most samples first: sample j works on a prefix
    at, n, du, dv = at[order], n[order], du[order], dv[order]
    z = depth.reshape(-1)[at].astype(np.float64)
    zz = z + 0.5 * delta[2]  # the path starts at s = -1/2: the surface point seen from p - Delta / 2
    x = rays[0].reshape(-1)[at] * z + 0.5 * delta[0]
    y = rays[1].reshape(-1)[at] * z + 0.5 * delta[1]
    ua = ((K[0, 0] * x + K[0, 1] * y) / zz + K[0, 2]).astype(np.float32)
    va = (K[1, 1] * y / zz + K[1, 2]).astype(np.float32)
    inv = (1.0 / n).astype(np.float32)
    flat = src.reshape(3, -1)
    acc = np.zeros((3, at.size), np.float32)
    counts = np.searchsorted(-n, -np.arange(int(n[0])), side="left")  # pixels with more than j samples
    for j, m in enumerate(counts):
        s = inv[:m] * np.float32(j + 0.5)
        acc[:, :m] += _bilinear(flat, ua[:m] + du[:m] * s, va[:m] + dv[:m] * s, W, H)
    acc *= inv
    mean = np.empty_like(acc)
    mean[:, order] = acc
    return mean


def _bilinear(flat: np.ndarray, u: np.ndarray, v: np.ndarray, W: int, H: int) -> np.ndarray:
    """(3, N) bilinear samples of the image ``flat`` (3, H*W) at pixel coordinates (u, v) (N,), edges
    clamped."""
    u = np.clip(u, 0, W - 1)
    v = np.clip(v, 0, H - 1)
    x0 = np.minimum(u.astype(np.intp), max(W - 2, 0))
    y0 = np.minimum(v.astype(np.intp), max(H - 2, 0))
    fx = u - x0.astype(np.float32)
    fy = v - y0.astype(np.float32)
    i00 = y0 * W + x0
    i10 = i00 + int(W > 1)
    i01 = i00 + W * int(H > 1)
    i11 = i01 + int(W > 1)
    out = np.empty((3, u.size), np.float32)
    for c in range(3):
        f = flat[c]
        top = np.take(f, i00)
        right = np.take(f, i10)
        right -= top
        right *= fx
        top += right
        bot = np.take(f, i01)
        right = np.take(f, i11)
        right -= bot
        right *= fx
        bot += right
        bot -= top
        bot *= fy
        np.add(top, bot, out=out[c])
    return out


def draw_shake(params: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    """(3,) the mount's displacement during one exposure, ego frame (m): N(0, 0.1 sigma) in x and y,
    N(0, 0.05 sigma) in z, clipped at 3 sigma: :func:`tolid_sim.conditions.faults.vibration_jitter`."""
    sigma = float(params["translation_std_m"])
    if not sigma >= 0:
        raise UserError(f"motion_blur: translation_std_m {sigma} must be >= 0")
    return vibration_jitter(1, sigma, rng)[0]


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
