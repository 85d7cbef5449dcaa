"""Typed, validated rig specs (LiDARs, cameras, mounts) loaded from YAML.

Angles are radians in code; YAML gives them in degrees only in fields named ``*_deg``. Mount poses are
in the ego frame (x forward, y left, z up, origin at the rear axle on the ground). A camera mount
describes a forward-looking body frame (x = optical axis, y left, z up); the OpenCV optical frame is
derived from it with :data:`tolid_sim.geometry.R_BODY_FROM_OPENCV`.

Every number is finite and within the physical bounds of :mod:`tolid_sim.bounds` (rays per sweep,
channels, columns, range, noise, rates, image size, mount distance, ...); a value outside one is a
:class:`SpecError` whose one line names the field, the bound and its name in ``tolid_sim/bounds.py``.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from . import geometry
from .bounds import (
    MAX_CHANNELS,
    MAX_IMAGE_PIXELS,
    MAX_MOUNT_TRANSLATION_M,
    MAX_NAME_LENGTH,
    MAX_RAYS_PER_SWEEP,
    at_least,
    at_most,
    cite,
    count_at_most,
    within,
)
from .errors import SpecError, UserError, format_validation_error, load_yaml_file


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# Every float of a spec is finite (pydantic's plain ``float`` takes nan and inf); physical bounds come
# from :mod:`tolid_sim.bounds` and their messages name the bound.
_SENSOR = "that a real sensor reaches"
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
Vec3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]
AngleDeg = Annotated[
    float,
    Field(allow_inf_nan=False),
    at_most(
        "MAX_ABS_ANGLE_DEG", "deg", what="of a full turn", fix="give an angle within one turn", magnitude=True
    ),
]
RateHz = Annotated[
    float, Field(gt=0, allow_inf_nan=False), within("MIN_RATE_HZ", "MAX_RATE_HZ", "Hz", _SENSOR)
]


def _short_name(v: str) -> str:
    if len(v) > MAX_NAME_LENGTH:
        raise ValueError(
            f"a name of {len(v)} characters exceeds the {MAX_NAME_LENGTH} allowed "
            f"({cite('MAX_NAME_LENGTH')}); give a shorter name"
        )
    return v


Name = Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$"), AfterValidator(_short_name)]


class Mount(_Strict):
    """Pose of a sensor in the ego frame: ``translation`` (m) and one rotation.

    The rotation is either ``rotation`` (quaternion w, x, y, z) or Euler angles (``rpy_deg`` or the
    shorthands ``roll_deg``/``pitch_deg``/``yaw_deg``), composed as Rz(yaw)·Ry(pitch)·Rx(roll).
    Positive pitch tilts the x axis down.
    """

    translation: Vec3
    rpy_deg: tuple[AngleDeg, AngleDeg, AngleDeg] | None = None
    roll_deg: AngleDeg | None = None
    pitch_deg: AngleDeg | None = None
    yaw_deg: AngleDeg | None = None
    rotation: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] | None = None

    @field_validator("translation")
    @classmethod
    def _near_ego(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        norm = math.hypot(*v)
        if norm > MAX_MOUNT_TRANSLATION_M:
            raise ValueError(
                f"|translation| {norm:g} m exceeds the {MAX_MOUNT_TRANSLATION_M:g} m a sensor can sit "
                f"from the ego origin ({cite('MAX_MOUNT_TRANSLATION_M')}); give metres in the ego frame"
            )
        return v

    @model_validator(mode="after")
    def _one_rotation(self) -> Mount:
        shorthand = (self.roll_deg, self.pitch_deg, self.yaw_deg)
        given = [self.rpy_deg is not None, any(a is not None for a in shorthand), self.rotation is not None]
        if sum(given) > 1:
            raise ValueError("give one of rpy_deg, roll_deg/pitch_deg/yaw_deg or rotation, not several")
        if self.rotation is not None and not math.isclose(
            float(np.linalg.norm(self.rotation)), 1, abs_tol=1e-3
        ):
            raise ValueError("rotation must be a unit quaternion (w, x, y, z)")
        return self

    def matrix(self) -> np.ndarray:
        """(3, 3) rotation of the mount frame in the ego frame."""
        if self.rotation is not None:
            q = np.asarray(self.rotation, dtype=np.float64)
            return geometry.quat_to_matrix(q / np.linalg.norm(q))
        if self.rpy_deg is not None:
            r, p, y = np.deg2rad(self.rpy_deg)
        else:
            r, p, y = (math.radians(a or 0.0) for a in (self.roll_deg, self.pitch_deg, self.yaw_deg))
        return geometry.rpy_to_matrix(r, p, y)

    def T_ego_from_mount(self) -> np.ndarray:
        """(4, 4) transform from the mount frame to the ego frame."""
        return geometry.make_transform(self.matrix(), self.translation)


class UniformBeams(_Strict):
    """Elevations spread evenly from ``min`` to ``max`` degrees (inclusive), ``count`` channels."""

    min: float = Field(ge=-90, le=90, allow_inf_nan=False)
    max: float = Field(ge=-90, le=90, allow_inf_nan=False)
    count: Annotated[int, Field(ge=1), at_most("MAX_CHANNELS", "channels", "lower count", _SENSOR)]

    @model_validator(mode="after")
    def _ordered(self) -> UniformBeams:
        if self.count > 1 and not self.min < self.max:
            raise ValueError(f"min ({self.min}) must be below max ({self.max})")
        return self


# A laser's origin lies inside its sensor head: the HDL-64E's lie at most 0.22 m from the sensor origin
# (ros-drivers/velodyne velodyne_pointcloud/params/64e_s3-xiesc.yaml: vert_offset_correction <= 0.2174 m,
# horiz_offset_correction +-0.026 m), the Ouster OS1's 0.016 m (lidar_origin_to_beam_origin_mm 15.806).
# 1 m is larger than any spinning head; more means metres were given in another unit or frame.
MAX_LASER_ORIGIN_OFFSET_M = 1.0


def _laser_origin(v: tuple[float, float, float]) -> tuple[float, float, float]:
    norm = math.hypot(*v)
    if norm > MAX_LASER_ORIGIN_OFFSET_M:
        raise ValueError(
            f"|offset| {norm:g} m exceeds the {MAX_LASER_ORIGIN_OFFSET_M:g} m a laser sits from its sensor "
            "origin (tolid_sim/spec.py MAX_LASER_ORIGIN_OFFSET_M); give metres (x, y, z) in the beam frame"
        )
    return v


class Beams(_Strict):
    """The channel table. ``elevation_deg`` is an explicit list (in channel/ring order) or uniform.

    Optional per-channel tables (each as long as the channel count): ``azimuth_offset_deg`` (added to the
    column azimuth, counter-clockwise from above positive), ``time_offset_us`` (firing delay after the
    column's time, >= 0) and ``origin_offset_m``: where channel j's laser sits in the head, (x, y, z)
    metres in the channel's *beam frame*, the sensor frame turned about its z axis by the beam's heading
    psi = column azimuth + azimuth offset (the head turns with the column): x along the beam's horizontal
    heading (cos psi, sin psi, 0), y to its left (-sin psi, cos psi, 0), z along the sensor's z. The ray
    starts there and its range is measured from there. The Velodyne driver's corrections of a laser at
    elevation v map to (-vert_offset_correction sin v, horiz_offset_correction,
    vert_offset_correction cos v) (ros-drivers/velodyne velodyne_pointcloud/src/lib/rawdata.cc); Ouster's
    beam origin n at beam azimuth angle b (deg, clockwise) to (n cos b, n sin b, 0) (ouster-sdk
    ouster_core/src/xyzlut.cpp). Absent: every laser at the sensor origin.
    """

    elevation_deg: list[Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)]] | UniformBeams
    azimuth_offset_deg: (
        list[
            Annotated[
                FiniteFloat,
                at_most("MAX_CHANNEL_AZIMUTH_OFFSET_DEG", "deg", what=_SENSOR, magnitude=True),
            ]
        ]
        | None
    ) = None
    time_offset_us: list[Annotated[NonNegFloat, at_most("MAX_TIME_OFFSET_US", "us", what=_SENSOR)]] | None = (
        None
    )
    origin_offset_m: list[Annotated[Vec3, AfterValidator(_laser_origin)]] | None = None

    @field_validator("elevation_deg")
    @classmethod
    def _distinct(cls, v: list[float] | UniformBeams) -> list[float] | UniformBeams:
        if isinstance(v, list):
            if not v:
                raise ValueError("the beam list is empty; give at least one elevation angle")
            if len(v) > MAX_CHANNELS:
                raise ValueError(
                    f"{len(v)} channels exceed the {MAX_CHANNELS} {_SENSOR} ({cite('MAX_CHANNELS')}); "
                    "give fewer elevation angles"
                )
            rounded = np.round(np.asarray(v, dtype=np.float64), 6)
            if len(np.unique(rounded)) != len(rounded):
                dup = sorted({float(a) for a in rounded if (rounded == a).sum() > 1})
                raise ValueError(f"duplicated elevation angles {dup}; every channel needs its own angle")
        return v

    @model_validator(mode="after")
    def _per_channel_lengths(self) -> Beams:
        n = self.count
        for name in ("azimuth_offset_deg", "time_offset_us", "origin_offset_m"):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                raise ValueError(f"{name} has {len(values)} entries but there are {n} channels")
        return self

    @property
    def count(self) -> int:
        e = self.elevation_deg
        return e.count if isinstance(e, UniformBeams) else len(e)

    def elevations(self) -> np.ndarray:
        """(n_channels,) elevation angles in radians, in ring order."""
        e = self.elevation_deg
        if isinstance(e, UniformBeams):
            deg = np.linspace(e.min, e.max, e.count) if e.count > 1 else np.array([e.min])
        else:
            deg = np.asarray(e, dtype=np.float64)
        return np.deg2rad(deg)

    def azimuth_offsets(self) -> np.ndarray:
        """(n_channels,) per-channel azimuth offsets in radians (zeros when not given)."""
        if self.azimuth_offset_deg is None:
            return np.zeros(self.count)
        return np.deg2rad(np.asarray(self.azimuth_offset_deg, dtype=np.float64))

    def time_offsets(self) -> np.ndarray:
        """(n_channels,) per-channel firing-time offsets within a column, in seconds."""
        if self.time_offset_us is None:
            return np.zeros(self.count)
        return np.asarray(self.time_offset_us, dtype=np.float64) * 1e-6

    def origin_offsets(self) -> np.ndarray:
        """(n_channels, 3) laser origins in each channel's beam frame (see the class), metres; zeros when
        not given."""
        if self.origin_offset_m is None:
            return np.zeros((self.count, 3))
        return np.asarray(self.origin_offset_m, dtype=np.float64).reshape(self.count, 3)


class Azimuth(_Strict):
    """Horizontal pattern: a 360° spin or a forward field of view, by column count or resolution.

    Columns are fired in order of increasing time; a spin turns clockwise seen from above (as Velodyne
    and Hesai sensors do), a forward sensor scans from left (+fov/2) to right.
    """

    fov_deg: float = Field(default=360.0, gt=0, le=360, allow_inf_nan=False)
    center_deg: AngleDeg = 0.0
    columns: (
        Annotated[int, Field(ge=1), at_most("MAX_COLUMNS", "columns", "lower columns", _SENSOR)] | None
    ) = None
    resolution_deg: (
        Annotated[
            PositiveFloat,
            at_least(
                "MIN_AZIMUTH_RESOLUTION_DEG", "deg", "raise resolution_deg", "that a real sensor resolves"
            ),
        ]
        | None
    ) = None

    @model_validator(mode="after")
    def _one_density(self) -> Azimuth:
        if (self.columns is None) == (self.resolution_deg is None):
            raise ValueError("give exactly one of columns or resolution_deg")
        if self.resolution_deg is not None and self.resolution_deg > self.fov_deg:
            raise ValueError(f"resolution_deg {self.resolution_deg} exceeds fov_deg {self.fov_deg}")
        return self

    @property
    def spin(self) -> bool:
        return self.fov_deg >= 360.0

    @property
    def n_columns(self) -> int:
        if self.columns is not None:
            return self.columns
        assert self.resolution_deg is not None
        return max(1, round(self.fov_deg / self.resolution_deg))

    def angles(self) -> np.ndarray:
        """(n_columns,) azimuth of each column in the sensor frame, radians, in firing order."""
        n = self.n_columns
        fov, center = math.radians(self.fov_deg), math.radians(self.center_deg)
        if self.spin:  # clockwise from +x: azimuth decreasing with time
            return center - np.arange(n) * (2 * math.pi / n)
        step = fov / n
        return center + fov / 2 - (np.arange(n) + 0.5) * step


class RangeLimits(_Strict):
    min: Annotated[NonNegFloat, at_most("MAX_RANGE_M", "m", what=_SENSOR)] = 0.5
    max: Annotated[PositiveFloat, at_most("MAX_RANGE_M", "m", what=_SENSOR)] = 100.0

    @model_validator(mode="after")
    def _ordered(self) -> RangeLimits:
        if self.min >= self.max:
            raise ValueError(f"min ({self.min} m) must be below max ({self.max} m)")
        return self


class Noise(_Strict):
    """Gaussian range noise along the ray (``range_std_m`` in metres, 0 = off). ``constant``: the same
    standard deviation for every return. ``snr``: ``range_std_m`` is the datasheet's precision at its
    reference target (``reference_reflectivity`` at ``reference_range_m``, normal incidence) and the
    deviation grows as 1/sqrt(SNR) away from it (:func:`tolid_sim.lidar.realism.range_noise_factor`)."""

    model: Literal["constant", "snr"] = "constant"
    range_std_m: Annotated[
        NonNegFloat, at_most("MAX_RANGE_STD_M", "m", what="of range noise (real sensors: 1-5 cm)")
    ] = 0.0
    reference_reflectivity: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.1
    reference_range_m: Annotated[PositiveFloat, at_most("MAX_RANGE_M", "m", what=_SENSOR)] = 25.0


class Divergence(_Strict):
    """Beam divergence (full angles, mrad) sampled with ``subrays`` rays; the nearest return wins."""

    horizontal_mrad: Annotated[NonNegFloat, at_most("MAX_DIVERGENCE_MRAD", "mrad", what=_SENSOR)] = 3.0
    vertical_mrad: Annotated[NonNegFloat, at_most("MAX_DIVERGENCE_MRAD", "mrad", what=_SENSOR)] = 1.5
    subrays: Annotated[int, Field(ge=1), at_most("MAX_SUBRAYS", "sub-rays", "lower subrays", "per ray")] = 1


class Drop(_Strict):
    """Ray drop. ``none``; ``carla`` (CARLA ray_cast semantics); ``physical`` (return probability from
    a received-power SNR ∝ reflectivity·cos(incidence)/range², logistic around ``snr_threshold``)."""

    model: Literal["none", "carla", "physical"] = "none"
    general_rate: Probability = 0.0
    intensity_limit: Probability = 0.8
    zero_intensity: Probability = 0.4
    snr_threshold: Annotated[
        PositiveFloat,
        at_least("MIN_SNR_THRESHOLD", what="(a 1 % reflector at 1 km gives 1e-8)"),
        at_most("MAX_SNR_THRESHOLD", what="(a perfect reflector at 0.1 m)"),
    ] = 1e-6
    softness: Annotated[
        PositiveFloat, within("MIN_DROP_SOFTNESS", "MAX_DROP_SOFTNESS", what="in ln(SNR)")
    ] = 1.0


class Intensity(_Strict):
    """Return intensity. ``carla``: exp(−a·d). ``physical`` (raw received power, KITTI remission):
    (reflectivity + retro gain)·|cos θ|·exp(−2a·d) clipped to 1 (θ the incidence angle). ``calibrated``
    (the range-compensated reflectivity byte of Velodyne, Hesai and Ouster sensors): 0-100 for a diffuse
    surface by reflectivity·|cos θ|, 101-255 for a retroreflector by its retro gain, divided by 255
    (:mod:`tolid_sim.lidar.realism`). Values are scaled to [0, ``scale``] (255 for nuScenes, 1 for KITTI
    remission). ``atmosphere_attenuation`` (1/m) defaults to clear air at 905 nm (8.9e-5: Kim's model at
    23 km visibility, :func:`tolid_sim.lidar.realism.clear_air_extinction`)."""

    model: Literal["carla", "physical", "calibrated"] = "physical"
    atmosphere_attenuation: Annotated[
        NonNegFloat, at_most("MAX_ATMOSPHERE_ATTENUATION", "1/m", what="of dense fog")
    ] = 8.9e-5
    scale: Annotated[
        PositiveFloat,
        at_least("MIN_INTENSITY_SCALE", what="(KITTI remission uses 1)"),
        at_most("MAX_INTENSITY_SCALE", what="of a 16-bit intensity field"),
    ] = 255.0


def _too_many_rays(channels: int, columns: int, subrays: int) -> str | None:
    """The message when ``channels x columns x subrays`` exceeds MAX_RAYS_PER_SWEEP, else None."""
    rays = channels * columns * subrays
    if rays <= MAX_RAYS_PER_SWEEP:
        return None
    sub = f" x {subrays} sub-rays" if subrays > 1 else ""
    return (
        f"{columns} columns x {channels} channels{sub} = {rays:.3g} rays per sweep exceeds the "
        f"{MAX_RAYS_PER_SWEEP} {_SENSOR} ({cite('MAX_RAYS_PER_SWEEP')}); lower "
        + ("subrays, " if subrays > 1 else "")
        + "columns (or raise resolution_deg) or the channel count"
    )


class LidarSpec(_Strict):
    """One LiDAR. Its rays per sweep (channels x columns x divergence sub-rays) stay within
    :data:`tolid_sim.bounds.MAX_RAYS_PER_SWEEP`."""

    name: Name
    mount: Mount
    beams: Beams
    azimuth: Azimuth
    rate_hz: RateHz = 10.0
    range_m: RangeLimits = RangeLimits()
    noise: Noise = Noise()
    divergence: Divergence | None = None
    drop: Drop = Drop()
    intensity: Intensity = Intensity()
    rolling: bool = True
    motion_compensate: bool = True
    ego_returns: Literal["drop", "keep"] = "drop"
    """Returns on the ego vehicle's own body: ``drop`` removes them; ``keep`` keeps them, labelled with
    the sim class ``ego`` (nuScenes lidarseg labels such points ``vehicle.ego``, index 31)."""
    returns: Literal["strongest", "last", "dual"] = "strongest"
    """Which echoes of a beam the sensor reports: the ``strongest``, the ``last`` (farthest), or
    ``dual`` (the strongest and, when it is a different echo, the last; else the second strongest).
    Echoes come from divergence sub-rays that meet different surfaces and from transmissive surfaces
    (glass, foliage) and what lies behind them."""
    echo_separation_m: Annotated[
        PositiveFloat, at_most("MAX_ECHO_SEPARATION_M", "m", what="of a LiDAR pulse's length")
    ] = 1.0
    """Sub-ray and transmission echoes nearer to each other than this merge into one echo (one pulse):
    about c·τ/2 of the laser pulse (τ ≈ 5-7 ns for these sensors: ~1 m)."""
    no_return_points: Literal["omit", "origin"] = "omit"
    """A beam without a return: ``omit`` stores nothing; ``origin`` stores a point at the sensor origin
    (range 0, intensity 0, class ``ego``), so every sweep holds channels x columns points, as nuScenes
    LIDAR_TOP sweeps do (devkit issues #117 and #845: every column holds all 32 rings, rays without a
    return lie at radius < 1e-4 m and lidarseg labels them vehicle.ego)."""

    @field_validator("azimuth")
    @classmethod
    def _rays_bounded(cls, v: Azimuth, info: ValidationInfo) -> Azimuth:
        beams = info.data.get("beams")
        if isinstance(beams, Beams):
            msg = _too_many_rays(beams.count, v.n_columns, 1)
            if msg:
                raise ValueError(msg)
        return v

    @field_validator("divergence")
    @classmethod
    def _subrays_bounded(cls, v: Divergence | None, info: ValidationInfo) -> Divergence | None:
        beams, azimuth = info.data.get("beams"), info.data.get("azimuth")
        if v is not None and isinstance(beams, Beams) and isinstance(azimuth, Azimuth):
            msg = _too_many_rays(beams.count, azimuth.n_columns, v.subrays)
            if msg:
                raise ValueError(msg)
        return v

    @property
    def n_channels(self) -> int:
        return self.beams.count

    @property
    def rays_per_sweep(self) -> int:
        return self.n_channels * self.azimuth.n_columns

    @property
    def vertical_fov_deg(self) -> tuple[float, float]:
        e = np.rad2deg(self.beams.elevations())
        return float(e.min()), float(e.max())

    def T_ego_from_lidar(self) -> np.ndarray:
        return self.mount.T_ego_from_mount()


FocalPx = Annotated[PositiveFloat, at_most("MAX_FOCAL_LENGTH_PX", "px", what="of any real lens")]


class PinholeIntrinsics(_Strict):
    fx: FocalPx
    fy: FocalPx
    cx: FiniteFloat
    cy: FiniteFloat


class FovIntrinsics(_Strict):
    """Intrinsics from a horizontal FOV: fx = fy = (W/2) / tan(hfov/2), principal point at the centre
    unless given."""

    hfov_deg: Annotated[
        float,
        Field(gt=0, allow_inf_nan=False),
        at_least("MIN_CAMERA_HFOV_DEG", "deg", "raise hfov_deg", "of the narrowest real lens"),
    ]
    cx: FiniteFloat | None = None
    cy: FiniteFloat | None = None


ImageSide = Annotated[int, Field(gt=0), at_most("MAX_IMAGE_SIDE_PX", "px", what="of an image side")]


def _intrinsics_kind(v: Any) -> str:
    """Union tag: ``hfov_deg`` given means :class:`FovIntrinsics` (so errors name that model's fields)."""
    if isinstance(v, FovIntrinsics) or (isinstance(v, dict) and "hfov_deg" in v):
        return "FovIntrinsics"
    return "PinholeIntrinsics"


Intrinsics = Annotated[
    Annotated[PinholeIntrinsics, Tag("PinholeIntrinsics")] | Annotated[FovIntrinsics, Tag("FovIntrinsics")],
    Discriminator(_intrinsics_kind),
]


class CameraSpec(_Strict):
    """A pinhole camera; ``size`` (W, H) px within :data:`tolid_sim.bounds.MAX_IMAGE_PIXELS` in all."""

    name: Name
    size: tuple[ImageSide, ImageSide]
    intrinsics: Intrinsics
    mount: Mount
    rate_hz: RateHz = 12.0
    near_m: Annotated[PositiveFloat, at_least("MIN_CAMERA_NEAR_M", "m", what="clip plane")] = 0.1
    far_m: Annotated[PositiveFloat, at_most("MAX_CAMERA_FAR_M", "m", what="clip plane")] = 400.0

    @field_validator("size")
    @classmethod
    def _pixels_bounded(cls, v: tuple[int, int]) -> tuple[int, int]:
        W, H = v
        if W * H > MAX_IMAGE_PIXELS:
            raise ValueError(
                f"{W}x{H} = {W * H / 1e6:.1f} MP exceeds the {MAX_IMAGE_PIXELS / 1e6:.1f} MP per image "
                f"({cite('MAX_IMAGE_PIXELS')}; real cameras have 1-8 MP); give a smaller size"
            )
        return v

    @model_validator(mode="after")
    def _valid_camera(self) -> CameraSpec:
        W, H = self.size
        fx, fy, cx, cy = self.pinhole()
        if not (-0.5 <= cx < W - 0.5 and -0.5 <= cy < H - 0.5):
            raise ValueError(f"principal point ({cx:g}, {cy:g}) lies outside the {W}x{H} image")
        hfov = math.degrees(geometry.horizontal_fov(fx, cx, W))
        vfov = math.degrees(geometry.vertical_fov(fy, cy, H))
        if hfov > 179.0 or vfov > 179.0:
            raise ValueError(
                f"field of view {hfov:.1f}° x {vfov:.1f}° exceeds 179°; a pinhole camera cannot see that "
                "wide — raise fx/fy or use several cameras"
            )
        if self.near_m >= self.far_m:
            raise ValueError(f"near_m ({self.near_m}) must be below far_m ({self.far_m})")
        return self

    def pinhole(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels."""
        i = self.intrinsics
        if isinstance(i, PinholeIntrinsics):
            return i.fx, i.fy, i.cx, i.cy
        W, H = self.size
        if i.hfov_deg >= 180:
            raise ValueError(f"hfov_deg {i.hfov_deg} must be below 180")
        f = (W / 2) / math.tan(math.radians(i.hfov_deg) / 2)
        cx = (W - 1) / 2 if i.cx is None else i.cx
        cy = (H - 1) / 2 if i.cy is None else i.cy
        return f, f, cx, cy

    def K(self) -> np.ndarray:
        return geometry.intrinsic_matrix(*self.pinhole())

    @property
    def hfov_deg(self) -> float:
        fx, _, cx, _ = self.pinhole()
        return math.degrees(geometry.horizontal_fov(fx, cx, self.size[0]))

    def T_ego_from_cam(self) -> np.ndarray:
        """(4, 4) ego <- OpenCV optical frame."""
        R = self.mount.matrix() @ geometry.R_BODY_FROM_OPENCV
        return geometry.make_transform(R, self.mount.translation)


class RenderSettings(_Strict):
    """Camera image settings, the same for every camera of the rig (see ``tolid_sim.camera.QUALITY``).

    The defaults (``low``: no multisampling; no shadows) keep a nuScenes rig at 1.3-1.6 keyframes/s
    on two CPU cores with Mesa's llvmpipe; 4x multisampling (``medium``) or sun shadows each add about
    0.15 s per 1600x900 image there (``bench/generate.py``). Depth and labels never depend on them.
    """

    shadows: bool = False
    quality: Literal["low", "medium", "high"] = "low"
    jpeg_quality: int = Field(default=90, ge=1, le=100)


class EgoBody(_Strict):
    """The ego vehicle's box (m): LiDAR hits on it are dropped or kept per LiDAR (``ego_returns``)."""

    length: Annotated[PositiveFloat, at_most("MAX_VEHICLE_LENGTH_M", "m", what="of a road train")] = 4.6
    width: Annotated[PositiveFloat, at_most("MAX_VEHICLE_WIDTH_M", "m", what="of a mining truck")] = 1.9
    height: Annotated[PositiveFloat, at_most("MAX_VEHICLE_HEIGHT_M", "m", what="of a mining truck")] = 1.6
    rear_overhang: Annotated[NonNegFloat, at_most("MAX_VEHICLE_LENGTH_M", "m", what="of a road train")] = 1.0


class ConditionEntry(_Strict):
    """One adverse condition of a rig (:mod:`tolid_sim.conditions`), written ``fog:2`` or
    ``{name: fog, severity: 2}``; severity 1 (light), 2 (moderate) or 3 (heavy)."""

    name: Annotated[str, Field(strict=True)]
    severity: Annotated[int, Field(strict=True)]

    @model_validator(mode="before")
    @classmethod
    def _from_text(cls, data: Any) -> Any:
        from .conditions import parse_condition

        if not isinstance(data, str | dict | ConditionEntry):
            raise ValueError(
                f"{data!r}: expected a condition as NAME:SEVERITY (e.g. fog:2) or {{name: fog, severity: 2}}"
            )
        if isinstance(data, str):
            try:
                ref = parse_condition(data, "condition")
            except UserError as err:
                raise ValueError(str(err)) from None
            return {"name": ref.name, "severity": ref.severity}
        return data

    @model_validator(mode="after")
    def _known(self) -> ConditionEntry:
        from .conditions import condition_ref

        try:
            condition_ref(self.name, self.severity, "condition")
        except UserError as err:
            raise ValueError(str(err)) from None
        return self


class RigSpec(_Strict):
    """A sensor rig: one or more LiDARs and any number of cameras on the ego vehicle, captured under
    ``conditions`` (none: clear weather, a healthy sensor)."""

    name: Name
    description: str = ""
    lidars: Annotated[
        list[LidarSpec],
        Field(min_length=1),
        count_at_most("MAX_LIDARS_PER_RIG", "lidars", "split the rig"),
    ]
    cameras: Annotated[
        list[CameraSpec], count_at_most("MAX_CAMERAS_PER_RIG", "cameras", "split the rig")
    ] = []
    render: RenderSettings = RenderSettings()
    ego: EgoBody = EgoBody()
    conditions: list[ConditionEntry] = []

    @model_validator(mode="before")
    @classmethod
    def _single_lidar(cls, data: Any) -> Any:
        if isinstance(data, dict) and "lidar" in data:
            if "lidars" in data:
                raise ValueError("give either lidar (one) or lidars (a list), not both")
            data = dict(data)
            data["lidars"] = [data.pop("lidar")]
        return data

    @model_validator(mode="after")
    def _unique_names(self) -> RigSpec:
        names = [s.name for s in self.lidars] + [c.name for c in self.cameras]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"sensor names must be unique; repeated: {', '.join(dup)}")
        return self

    @model_validator(mode="after")
    def _conditions_apply(self) -> RigSpec:
        from .conditions import check_distinct
        from .conditions.faults import check_rig_conditions

        try:
            check_distinct(self.condition_refs(), "conditions")
            check_rig_conditions(self)
        except UserError as err:
            raise ValueError(str(err)) from None
        return self

    def condition_refs(self) -> list[Any]:
        """The rig's conditions as :class:`tolid_sim.conditions.ConditionRef`, in the order given."""
        from .conditions import ConditionRef

        return [ConditionRef(c.name, c.severity) for c in self.conditions]

    def condition_set(self) -> Any:
        """The rig's :class:`tolid_sim.conditions.ConditionSet`."""
        from .conditions import ConditionSet

        return ConditionSet(tuple(self.condition_refs()))

    def with_conditions(self, refs: list[Any]) -> RigSpec:
        """This rig under its own conditions plus ``refs``, named ``<name>-<slug>`` (``nuscenes-fog-2``);
        :class:`SpecError` when two give the same condition or one cannot apply to the rig."""
        from .conditions import ConditionSet

        if not refs:
            return self
        slug = ConditionSet(tuple(refs)).slug
        data = self.to_dict()
        data["name"] = f"{self.name}-{slug}"
        data["conditions"] = [
            *data.get("conditions", []),
            *({"name": r.name, "severity": r.severity} for r in refs),
        ]
        return load_rig_dict(data, f"rig {self.name} with --condition {', '.join(map(str, refs))}")

    @property
    def lidar(self) -> LidarSpec:
        """The first (main) LiDAR."""
        return self.lidars[0]

    def camera(self, name: str) -> CameraSpec:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(f"rig {self.name!r} has no camera {name!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict that :func:`load_rig_dict` turns back into an equal spec (a rig without conditions
        has no ``conditions`` key, so its digest is what it was before conditions existed)."""
        out = self.model_dump(mode="json", exclude_none=True)
        if not out.get("conditions"):
            out.pop("conditions", None)
        return out

    def digest(self) -> str:
        """sha256 of the canonical JSON of the spec (manifest pairing and resume checks)."""
        canon = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canon.encode()).hexdigest()


def load_rig_dict(data: Any, source: str = "<spec>") -> RigSpec:
    """Validate a parsed YAML mapping; :class:`SpecError` with a one-line message on any problem."""
    if data is None:
        raise SpecError(f"{source}: the file is empty; expected a mapping with keys name, lidar(s), cameras")
    if not isinstance(data, dict):
        raise SpecError(
            f"{source}: expected a mapping with keys name, lidar(s), cameras; got {type(data).__name__}"
        )
    try:
        return RigSpec.model_validate(data)
    except ValidationError as err:
        raise SpecError(
            format_validation_error(err, source, "see sensors/*.yaml for the accepted fields")
        ) from None


def load_rig(path_or_preset: str | Path) -> RigSpec:
    """Load a rig from a YAML path or a preset name (see :func:`tolid_sim.presets.resolve`)."""
    from .presets import resolve

    path = resolve("sensors", path_or_preset)
    return load_rig_dict(load_yaml_file(path), str(path))


def dump_rig(spec: RigSpec, path: str | Path) -> None:
    """Write ``spec`` as YAML (round-trips through :func:`load_rig`)."""
    Path(path).write_text(yaml.safe_dump(spec.to_dict(), sort_keys=False))
