"""Waymo Open Dataset v2 (parquet components): the reader of real and sim corpora and the sim writer.

Layout (v2 "modular format"; ``waymo_open_dataset/v2/__init__.py`` ``TAG_BY_COMPONENT`` names the
folders, ``v2/perception/{lidar,context,pose,segmentation,camera_image}.py`` the columns)::

    <root>/<split>/<component>/<segment>.parquet     split: training, validation, testing

    lidar               key.segment_context_name, key.frame_timestamp_micros, key.laser_name,
                        [LiDARComponent].range_image_return{1,2}.values (float32, H*W*4) / .shape
                        (H, W, 4): channel 0 range (m), 1 intensity, 2 elongation, 3 in a no-label zone
    lidar_calibration   key.segment_context_name, key.laser_name,
                        [LiDARCalibrationComponent].extrinsic.transform (16 float64, row-major,
                        LiDAR -> vehicle), .beam_inclination.min / .max (rad) / .values (rad, ascending,
                        optional)
    lidar_segmentation  keys as lidar, [LiDARSegmentationLabelComponent].range_image_return{1,2}.values
                        (int32, H*W*2) / .shape: channel 0 instance id, channel 1 semantic class
                        (TOP LiDAR only, not every frame)
    vehicle_pose        key.segment_context_name, key.frame_timestamp_micros,
                        [VehiclePoseComponent].world_from_vehicle.transform
    camera_image        key.segment_context_name, key.frame_timestamp_micros, key.camera_name,
                        [CameraImageComponent].image (JPEG), .pose.transform (world <- vehicle at the
                        image), .pose_timestamp (s), .velocity..., .rolling_shutter_params...
    camera_calibration  key.segment_context_name, key.camera_name, [CameraCalibrationComponent]
                        .intrinsic.{f_u,f_v,c_u,c_v,k1,k2,p1,p2,k3}, .extrinsic.transform (camera ->
                        vehicle; camera frame x forward, y left, z up), .width, .height,
                        .rolling_shutter_direction

Range image -> points as the official ``v2/perception/utils/lidar_utils.convert_range_image_to_
point_cloud`` with ``range_image_utils`` does it: the row inclinations are the calibration's
``beam_inclination.values`` or, when absent, ``H`` values uniform between min and max at the row centres
(``compute_inclination``), reversed so that row 0 is the highest beam; column ``c`` of ``W`` has the
sensor-frame azimuth ``((W - c - 0.5) / W * 2 - 1) * pi - atan2(E[1, 0], E[0, 0])`` (the extrinsic's yaw
corrected, so columns are vehicle-frame azimuths); a pixel with range > 0 is a point. The TOP LiDAR's
per-pixel pose (``lidar_pose``, rolling-shutter compensation) is not applied: the reader ignores it, so
points of a moving vehicle are off by the motion during the sweep (under 0.1 s x speed). Return 2 is read
by default as extra points after return 1 (``returns=(1,)`` keeps the first only). Points are returned
in the LiDAR frame with ``T_ego_from_lidar`` the extrinsic (vehicle frame = ego frame), so
``T_ego_from_lidar @ points`` are the official vehicle-frame points.

Camera images live inside the parquet files; tolid reads image files, so the reader writes each image
it hands out once to an image cache (``image_cache``, default ``$XDG_CACHE_HOME/tolid-sim/waymo/<hash
of the root>``) and points the view there. Lens distortion (k1..k3, p1, p2) is not applied: ``K`` is the
pinhole part.

The sim writer (``--format waymo``) writes the same components (split ``training``, one segment per
scene, the rig's first LiDAR as ``TOP`` with its segmentation labels, cameras by their Waymo name
(CAM_FRONT, CAM_FRONT_LEFT, CAM_FRONT_RIGHT as FRONT, FRONT_LEFT, FRONT_RIGHT) or ids 6, 7, ... for the
rig's other cameras, read back as CAMERA_6, ...). Each point goes to the row of its ring (the rig spec's beam
elevations, written as ``beam_inclination.values``) and the column of its azimuth; the nearest point of a
pixel is return 1, the second nearest return 2, any further one is dropped (counted in the frame
fragment; 113 of 158 625 points, 0.07 %, in a frame of the tiny urban test scene through the waymo rig).
Read back, a point keeps its range exactly, takes its column's azimuth (at most range x pi / W sideways)
and its ring's nominal elevation: a sim sweep is motion compensated to the sweep end, so a point fired
earlier sits off its beam's elevation by the ego motion since its firing (up to ~0.3 m at 6 m in the test
scene, where real Waymo data keeps the raw elevation and the per-pixel pose instead). Range images carry
-1 in every channel of a pixel without a return, elongation and the no-label-zone flag 0 for a return.
The parquet bytes depend only on the frames (and the pyarrow version): no timestamps are written.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tempfile
from collections import defaultdict
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..classes import SIM_CLASSES
from ..errors import UserError
from ..geometry import intrinsic_matrix, invert_transform
from ..verify import Thresholds, VerifyReport
from . import io
from .capture import CameraView, FrameCapture, LidarCapture, LidarFrame, Sample
from .record import CorpusFormat, LabelSpace, WriterArgs

if TYPE_CHECKING:
    from ..spec import RigSpec

WAYMO_RAW: dict[int, str] = {
    0: "undefined", 1: "car", 2: "truck", 3: "bus", 4: "other_vehicle", 5: "motorcyclist",
    6: "bicyclist", 7: "pedestrian", 8: "sign", 9: "traffic_light", 10: "pole", 11: "construction_cone",
    12: "bicycle", 13: "motorcycle", 14: "building", 15: "vegetation", 16: "tree_trunk", 17: "curb",
    18: "road", 19: "lane_marker", 20: "other_ground", 21: "walkable", 22: "sidewalk",
}  # fmt: skip
"""Waymo's 3D segmentation classes (``protos/segmentation.proto``, ``Segmentation.Type``: TYPE_UNDEFINED
= 0 ... TYPE_SIDEWALK = 22), named without the ``TYPE_`` prefix in lower case."""
WAYMO22: tuple[str, ...] = tuple(WAYMO_RAW[i] for i in range(1, 23))
"""The 22 training classes (every class but undefined) in the order of their ids."""

LABELS = LabelSpace(
    raw_names=WAYMO_RAW,
    # Waymo has rider classes (bicyclist, motorcyclist) as SemanticKITTI; it has no parking, terrain,
    # fence or barrier class: parking is road, terrain is walkable ("grassy hill" etc.), a wall is part of
    # a building, and fences and barriers are undefined.
    sim_to_raw={
        "unlabeled": 0, "car": 1, "truck": 2, "bus": 3, "trailer": 4, "construction_vehicle": 4,
        "motorcycle": 13, "bicycle": 12, "pedestrian": 7, "cyclist": 6, "motorcyclist": 5, "road": 18,
        "lane_marking": 19, "parking": 18, "sidewalk": 22, "curb": 17, "other_ground": 20, "terrain": 21,
        "building": 14, "wall": 14, "fence": 0, "barrier": 0, "pole": 10, "traffic_sign": 8,
        "traffic_cone": 11, "vegetation": 15, "trunk": 16, "ego": 0, "weather": 0, "noise": 0,
    },
    class_set="waymo22",
    classes=WAYMO22,
    raw_to_class={i: WAYMO_RAW[i] for i in range(1, 23)},
    to_shared10={
        "car": "car", "bicycle": "bicycle", "bicyclist": "bicycle", "motorcycle": "motorcycle",
        "motorcyclist": "motorcycle", "truck": "truck", "bus": "other-vehicle",
        "other_vehicle": "other-vehicle", "pedestrian": "pedestrian", "road": "driveable_surface",
        "lane_marker": "driveable_surface", "sidewalk": "sidewalk", "walkable": "terrain",
        "vegetation": "vegetation", "tree_trunk": "vegetation",
    },
    other_sets={
        # nuScenes merges riders into their vehicles; other_vehicle has no single nuScenes class
        "nuscenes16": {
            1: "car", 2: "truck", 3: "bus", 5: "motorcycle", 6: "bicycle", 7: "pedestrian", 8: "manmade",
            9: "manmade", 10: "manmade", 11: "traffic_cone", 12: "bicycle", 13: "motorcycle",
            14: "manmade", 15: "vegetation", 16: "vegetation", 17: "sidewalk", 18: "driveable_surface",
            19: "driveable_surface", 20: "other_flat", 21: "terrain", 22: "sidewalk",
        },
        # SemanticKITTI-19 as its learning_map merges: bus -> other-vehicle, lane-marking -> road
        "semantickitti19": {
            1: "car", 2: "truck", 3: "other-vehicle", 4: "other-vehicle", 5: "motorcyclist",
            6: "bicyclist", 7: "person", 8: "traffic-sign", 10: "pole", 12: "bicycle", 13: "motorcycle",
            14: "building", 15: "vegetation", 16: "trunk", 17: "sidewalk", 18: "road", 19: "road",
            20: "other-ground", 21: "terrain", 22: "sidewalk",
        },
    },
)  # fmt: skip
"""The Waymo label space: the 23 segmentation classes, the raw class of each sim class, Waymo-22, its
shared-10 map, and the maps to nuScenes-16 and SemanticKITTI-19."""

LASER_NAMES: dict[int, str] = {0: "UNKNOWN", 1: "TOP", 2: "FRONT", 3: "SIDE_LEFT", 4: "SIDE_RIGHT", 5: "REAR"}
"""``v2/perception/lidar.py`` ``LaserName``."""
CAMERA_NAMES: dict[int, str] = {
    0: "UNKNOWN", 1: "FRONT", 2: "FRONT_LEFT", 3: "FRONT_RIGHT", 4: "SIDE_LEFT", 5: "SIDE_RIGHT",
}  # fmt: skip
"""``v2/perception/camera_image.py`` ``CameraName``; the sim writer numbers other cameras from 6."""
SPLITS = ("training", "validation", "testing")
TOP = 1
GLOBAL_SHUTTER = 5  # context.py RollingShutterReadOutDirection.GLOBAL_SHUTTER

T_WAYMOCAM_FROM_OPENCV = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
"""OpenCV optical frame (x right, y down, z forward) -> Waymo camera frame (x forward, y left, z up)."""

_KEY = "key."
_LIDAR = "[LiDARComponent]."
_CALIB = "[LiDARCalibrationComponent]."
_SEG = "[LiDARSegmentationLabelComponent]."
_POSE = "[VehiclePoseComponent].world_from_vehicle.transform"
_CAM = "[CameraImageComponent]."
_CAMCAL = "[CameraCalibrationComponent]."
_SEGMENT_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


# ---------------------------------------------------------------- range image geometry (both directions)


def row_inclinations(height: int, values: Sequence[float] | None, lo: float, hi: float) -> np.ndarray:
    """(H,) inclination of each range image row, radians, row 0 the highest: ``values`` (ascending, as
    stored) reversed, or, when None, ``H`` row centres uniform between ``lo`` and ``hi`` reversed
    (``range_image_utils.compute_inclination`` then ``tf.reverse`` in ``lidar_utils``)."""
    if values is None:
        values = lo + (0.5 + np.arange(height)) / height * (hi - lo)
    return np.asarray(values, dtype=np.float64)[::-1].copy()


def column_azimuths(width: int, extrinsic: np.ndarray) -> np.ndarray:
    """(W,) sensor-frame azimuth of each range image column, radians (``compute_range_image_polar``):
    ``((W - c - 0.5) / W * 2 - 1) * pi`` minus the extrinsic's yaw."""
    yaw = math.atan2(extrinsic[1, 0], extrinsic[0, 0])
    ratios = (np.arange(width, 0, -1, dtype=np.float64) - 0.5) / width
    return (ratios * 2.0 - 1.0) * np.pi - yaw


def range_image_points(ranges: np.ndarray, inclination: np.ndarray, extrinsic: np.ndarray) -> np.ndarray:
    """(H, W, 3) points in the LiDAR frame of an (H, W) range image (``compute_range_image_cartesian``
    before the extrinsic is applied); pixels with range <= 0 hold no point."""
    H, W = ranges.shape
    az = column_azimuths(W, extrinsic)[None, :]
    inc = inclination[:, None]
    r = ranges.astype(np.float64)
    return np.stack([np.cos(az) * np.cos(inc) * r, np.sin(az) * np.cos(inc) * r, np.sin(inc) * r], axis=-1)


def pixel_of_points(points: np.ndarray, width: int, extrinsic: np.ndarray) -> np.ndarray:
    """(N,) range image column of each LiDAR-frame point: the column whose azimuth
    (:func:`column_azimuths`) is nearest to the point's."""
    yaw = math.atan2(extrinsic[1, 0], extrinsic[0, 0])
    azimuth = np.arctan2(points[:, 1], points[:, 0]) + yaw
    c = width - 0.5 - width * (azimuth / np.pi + 1.0) / 2.0
    return np.floor(c + 0.5).astype(np.int64) % width


def place_points(
    rows: np.ndarray, cols: np.ndarray, ranges: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    """(N,) return of each point in its pixel: 0 for the nearest point of the pixel, 1 for the second
    nearest, -1 for any further one (dropped) and for a range <= 0."""
    H, W = shape
    order = np.lexsort((ranges, rows * W + cols))
    pixel = (rows * W + cols)[order]
    first = np.r_[True, pixel[1:] != pixel[:-1]]
    start = np.maximum.accumulate(np.where(first, np.arange(len(pixel)), 0))
    rank = np.arange(len(pixel)) - start
    out = np.full(len(pixel), -1, dtype=np.int64)
    out[order] = np.where(rank < 2, rank, -1)
    return np.where(ranges > 0, out, -1)


# ---------------------------------------------------------------- parquet helpers


def _pa():
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


def _list_array(values: np.ndarray, dtype: Any) -> Any:
    """A one-row Arrow list column holding the flat ``values``."""
    pa, _ = _pa()
    flat = pa.array(np.ascontiguousarray(values).ravel(), type=dtype)
    return pa.ListArray.from_arrays(pa.array([0, len(flat)], type=pa.int32()), flat)


def _fixed_list(rows: Sequence[Sequence[float]], dtype: Any, size: int) -> Any:
    pa, _ = _pa()
    flat = pa.array(np.asarray(rows, dtype=np.float64 if dtype == pa.float64() else np.int32).ravel(), dtype)
    return pa.FixedSizeListArray.from_arrays(flat, size)


def read_parquet(path: Path, columns: list[str] | None = None, filters: list | None = None) -> Any:
    """The Arrow table of ``path`` (only ``columns``, rows matching ``filters``); :class:`UserError`
    naming the file when it is missing, not Parquet, or lacks a column."""
    pa, pq = _pa()
    if not path.is_file():
        raise UserError(f"{path}: Waymo component file not found")
    names = _schema_names(path)
    missing = [c for c in columns or [] if c not in names]
    if missing:
        raise UserError(f"{path}: column {missing[0]!r} missing (expected the Waymo v2 component columns)")
    try:
        return pq.read_table(path, columns=columns, filters=filters)
    except (pa.ArrowException, OSError) as err:
        raise UserError(f"{path}: cannot read the Parquet file ({str(err)[:120]})") from None


def _schema_names(path: Path) -> list[str]:
    """The column names of the Parquet file ``path``; :class:`UserError` naming it when unreadable."""
    pa, pq = _pa()
    try:
        return list(pq.read_schema(path).names)
    except (pa.ArrowException, OSError) as err:
        raise UserError(f"{path}: not a readable Parquet file ({str(err)[:120]})") from None


def _cell(table: Any, column: str, row: int, path: Path) -> Any:
    """The Python value of ``column`` at ``row``; :class:`UserError` naming the file when it is null."""
    if column not in table.column_names:
        raise UserError(f"{path}: column {column!r} missing")
    value = table.column(column)[row]
    if not value.is_valid:
        raise UserError(f"{path}: row {row} {column!r} is null")
    return value


def _array(table: Any, column: str, row: int, path: Path, dtype: Any) -> np.ndarray:
    return np.asarray(_cell(table, column, row, path).values.to_numpy(zero_copy_only=False), dtype=dtype)


def _transform(table: Any, column: str, row: int, path: Path) -> np.ndarray:
    T = _array(table, column, row, path, np.float64)
    if T.size != 16 or not np.isfinite(T).all():
        raise UserError(f"{path}: row {row} {column!r} is not 16 finite numbers (a row-major 4x4 transform)")
    return T.reshape(4, 4)


def _image(table: Any, prefix: str, row: int, path: Path, channels: int, dtype: Any) -> np.ndarray | None:
    """(H, W, channels) range image ``<prefix>.values`` / ``.shape`` at ``row``; None when null."""
    if f"{prefix}.values" not in table.column_names or not table.column(f"{prefix}.values")[row].is_valid:
        return None
    values = _array(table, f"{prefix}.values", row, path, dtype)
    shape = tuple(int(v) for v in _array(table, f"{prefix}.shape", row, path, np.int64))
    if len(shape) != 3 or shape[2] != channels or math.prod(shape) != values.size:
        raise UserError(
            f"{path}: row {row} {prefix}: shape {list(shape)} does not fit {values.size} values "
            f"(expected [H, W, {channels}])"
        )
    return values.reshape(shape)


# ---------------------------------------------------------------- writer (sim corpora)

FRAME_COMPONENTS = ("lidar", "lidar_segmentation", "vehicle_pose", "camera_image")
"""Components with a row per frame (and laser or camera)."""
SEGMENT_COMPONENTS = ("lidar_calibration", "camera_calibration")
"""Components with a row per segment (and laser or camera)."""


def _segment_name(scene_name: str) -> str:
    if not _SEGMENT_NAME.match(scene_name):
        raise UserError(
            f"scene name {scene_name!r}: a Waymo segment name takes letters, digits, '_', '.', '-'"
        )
    return scene_name


_NUSCENES_CAMERAS = {"CAM_FRONT": 1, "CAM_FRONT_LEFT": 2, "CAM_FRONT_RIGHT": 3}


def camera_ids(channels: Sequence[str]) -> dict[str, int]:
    """Waymo ``camera_name`` of each camera channel: its ``CameraName`` id where the channel is a Waymo
    name (FRONT, ...) or a nuScenes front camera (CAM_FRONT -> FRONT, CAM_FRONT_LEFT -> FRONT_LEFT,
    CAM_FRONT_RIGHT -> FRONT_RIGHT), else 6, 7, ... in the order given."""
    by_name = {v: k for k, v in CAMERA_NAMES.items() if k} | _NUSCENES_CAMERAS
    out: dict[str, int] = {}
    for c in channels:  # a name whose id is taken (FRONT and CAM_FRONT in one rig) counts as other
        if c in by_name and by_name[c] not in out.values():
            out[c] = by_name[c]
    for c in channels:
        if c not in out:
            out[c] = 6 + sum(1 for v in out.values() if v >= 6)
    return out


def _keys(segment: str, ts: int | None, name_key: str | None = None, name: int | None = None) -> dict:
    pa, _ = _pa()
    cols = {f"{_KEY}segment_context_name": pa.array([segment], pa.string())}
    if ts is not None:
        cols[f"{_KEY}frame_timestamp_micros"] = pa.array([ts], pa.int64())
    if name_key is not None:
        cols[f"{_KEY}{name_key}"] = pa.array([name], pa.int8())
    return cols


def _range_images(lidar: LidarCapture, elevations: np.ndarray, width: int, intensity_scale: float) -> tuple:
    """(2, H, W, 4) float32 range images and (2, H, W, 2) int32 segmentation images (return 1, 2) of the
    sweep, and the number of points dropped (a third or further point in a pixel, or range 0). Rows are
    the rings by descending elevation."""
    H = len(elevations)
    ring = lidar.ring.astype(np.int64)
    if len(ring) and ring.max() >= H:
        raise UserError(f"LiDAR {lidar.channel}: ring {ring.max()} but the rig spec has {H} beams")
    row_of_ring = np.empty(H, dtype=np.int64)
    row_of_ring[np.argsort(-elevations, kind="stable")] = np.arange(H)
    points = lidar.points.astype(np.float64)
    rows = row_of_ring[ring]
    cols = pixel_of_points(points, width, lidar.T_ego_from_sensor)
    ranges = np.linalg.norm(points, axis=1)
    ret = place_points(rows, cols, ranges, (H, width))
    keep = ret >= 0
    ri = np.full((2, H, width, 4), -1.0, dtype=np.float32)
    seg = np.zeros((2, H, width, 2), dtype=np.int32)
    at = (ret[keep], rows[keep], cols[keep])
    ri[at] = np.stack(
        [ranges[keep], lidar.intensity[keep] / intensity_scale, np.zeros(keep.sum()), np.zeros(keep.sum())],
        -1,
    )
    sim = lidar.sim_class[keep].astype(np.int64)
    thing = np.array([c.thing for c in SIM_CLASSES])[sim]
    seg[at] = np.stack([np.where(thing, lidar.instance[keep], 0), LABELS.sim_raw_ids()[sim]], -1)
    return ri, seg, int((~keep).sum())


def _lidar_parts(segment: str, ts: int, ri: np.ndarray, seg: np.ndarray) -> tuple[dict, dict]:
    pa, _ = _pa()
    lidar, labels = _keys(segment, ts, "laser_name", TOP), _keys(segment, ts, "laser_name", TOP)
    for k in (0, 1):
        lidar[f"{_LIDAR}range_image_return{k + 1}.values"] = _list_array(ri[k], pa.float32())
        lidar[f"{_LIDAR}range_image_return{k + 1}.shape"] = _fixed_list([ri[k].shape], pa.int32(), 3)
        labels[f"{_SEG}range_image_return{k + 1}.values"] = _list_array(seg[k], pa.int32())
        labels[f"{_SEG}range_image_return{k + 1}.shape"] = _fixed_list([seg[k].shape], pa.int32(), 3)
    return lidar, labels


def _lidar_calibration(segment: str, extrinsic: np.ndarray, elevations: np.ndarray) -> dict:
    pa, _ = _pa()
    ascending = np.sort(elevations)
    cols = _keys(segment, None, "laser_name", TOP)
    cols[f"{_CALIB}extrinsic.transform"] = _fixed_list([extrinsic.ravel()], pa.float64(), 16)
    cols[f"{_CALIB}beam_inclination.min"] = pa.array([float(ascending[0])], pa.float64())
    cols[f"{_CALIB}beam_inclination.max"] = pa.array([float(ascending[-1])], pa.float64())
    cols[f"{_CALIB}beam_inclination.values"] = _list_array(ascending, pa.float64())
    return cols


def _camera_parts(segment: str, ts: int, frame: FrameCapture, jpeg_quality: int) -> tuple[list, list]:
    """(camera_image rows, camera_calibration rows) of the frame's cameras, one column dict each."""
    pa, _ = _pa()
    ids = camera_ids([c.channel for c in frame.cameras])
    images, calibs = [], []
    for cam in frame.cameras:
        img = _keys(segment, ts, "camera_name", ids[cam.channel])
        img[f"{_CAM}image"] = pa.array([io.jpeg_bytes(cam.rgb, jpeg_quality)], pa.binary())
        img[f"{_CAM}pose.transform"] = _fixed_list([cam.T_world_from_ego.ravel()], pa.float64(), 16)
        for kind, t in (("linear_velocity", pa.float32()), ("angular_velocity", pa.float64())):
            for axis in "xyz":
                img[f"{_CAM}velocity.{kind}.{axis}"] = pa.array([0.0], t)
        img[f"{_CAM}pose_timestamp"] = pa.array([float(cam.timestamp)], pa.float64())
        for name, value in (("shutter", 0.0), ("camera_trigger_time", cam.timestamp),
                            ("camera_readout_done_time", cam.timestamp)):  # fmt: skip
            img[f"{_CAM}rolling_shutter_params.{name}"] = pa.array([float(value)], pa.float64())
        images.append(img)
        cal = _keys(segment, None, "camera_name", ids[cam.channel])
        K = cam.K
        for name, value in (("f_u", K[0, 0]), ("f_v", K[1, 1]), ("c_u", K[0, 2]), ("c_v", K[1, 2])):
            cal[f"{_CAMCAL}intrinsic.{name}"] = pa.array([float(value)], pa.float64())
        for name in ("k1", "k2", "p1", "p2", "k3"):
            cal[f"{_CAMCAL}intrinsic.{name}"] = pa.array([0.0], pa.float64())
        extrinsic = cam.T_ego_from_sensor @ invert_transform(T_WAYMOCAM_FROM_OPENCV)
        cal[f"{_CAMCAL}extrinsic.transform"] = _fixed_list([extrinsic.ravel()], pa.float64(), 16)
        cal[f"{_CAMCAL}width"] = pa.array([cam.rgb.shape[1]], pa.int32())
        cal[f"{_CAMCAL}height"] = pa.array([cam.rgb.shape[0]], pa.int32())
        cal[f"{_CAMCAL}rolling_shutter_direction"] = pa.array([GLOBAL_SHUTTER], pa.int8())
        calibs.append(cal)
    return images, calibs


def _concat(rows: list[dict]) -> Any:
    pa, _ = _pa()
    return pa.concat_tables([pa.table(r) for r in rows])


def table_bytes(table: Any) -> bytes:
    """Parquet bytes of an Arrow table: zstd, one row group per row (a reader's filter on the keys then
    reads one frame), no pandas metadata and no timestamps (same table, same bytes, same pyarrow)."""
    pa, pq = _pa()
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd", row_group_size=1)
    return sink.getvalue().to_pybytes()


class WaymoWriter:
    """Writes one rig's corpus in the Waymo v2 layout (split ``training``, a segment per scene).

    A frame's rows go to ``.parts/<component>/sSSSSS_fFFFFFF.parquet``, then its fragment
    ``.frames/sSSSSS_fFFFFFF.json`` (the commit marker); :meth:`finalize` joins each scene's parts into
    ``training/<component>/<segment>.parquet``. The beam elevations and the column count come from the
    rig spec of the frames' first LiDAR: ``spec`` when given (the generator passes the rig it captures
    with), else ``rig`` loaded as a preset name or YAML path.
    """

    def __init__(
        self, root: str | Path, rig: str, jpeg_quality: int = 90, intensity_scale: float = 1.0,
        spec: RigSpec | None = None,
    ):  # fmt: skip
        self.root = Path(root)
        self.rig = rig
        self.spec = spec
        self.jpeg_quality = int(jpeg_quality)
        self.intensity_scale = float(intensity_scale)

    @cached_property
    def beams(self) -> tuple[np.ndarray, int]:
        """(elevations in ring order, radians; column count) of the rig's first LiDAR."""
        from ..spec import load_rig

        try:
            lidar = (self.spec if self.spec is not None else load_rig(self.rig)).lidars[0]
        except UserError as err:
            raise UserError(f"the Waymo writer needs the rig spec for its beam table: {err}") from None
        return np.asarray(lidar.beams.elevations(), dtype=np.float64), int(lidar.azimuth.n_columns)

    def _part(self, component: str, scene_index: int, frame_index: int) -> Path:
        return self.root / ".parts" / component / f"{io.fragment_stem(scene_index, frame_index)}.parquet"

    def frame_done(self, scene_index: int, frame_index: int) -> bool:
        return io.fragment_path(self.root, scene_index, frame_index).exists()

    def write_frame(self, frame: FrameCapture) -> None:
        """Write the frame's component rows (parts), then its fragment (the commit marker)."""
        if not frame.lidars:
            raise UserError("a Waymo frame needs a LiDAR sweep")
        segment, lidar = _segment_name(frame.scene_name), frame.lidars[0]
        elevations, width = self.beams
        ts = int(round(lidar.timestamp * 1e6))
        ri, seg, dropped = _range_images(lidar, elevations, width, self.intensity_scale)
        lidar_cols, seg_cols = _lidar_parts(segment, ts, ri, seg)
        pa, _ = _pa()
        pose = _keys(segment, ts)
        pose[_POSE] = _fixed_list([lidar.T_world_from_ego.ravel()], pa.float64(), 16)
        parts = {
            "lidar": [lidar_cols],
            "lidar_segmentation": [seg_cols],
            "vehicle_pose": [pose],
            "lidar_calibration": [_lidar_calibration(segment, lidar.T_ego_from_sensor, elevations)],
        }
        if frame.cameras:
            parts["camera_image"], parts["camera_calibration"] = _camera_parts(
                segment, ts, frame, self.jpeg_quality
            )
        for component, rows in parts.items():
            path = self._part(component, frame.scene_index, frame.frame_index)
            io.atomic_write_bytes(path, table_bytes(_concat(rows)))
        fragment = {
            "scene_index": frame.scene_index,
            "frame_index": frame.frame_index,
            "segment": segment,
            "timestamp_micros": ts,
            "points": len(lidar.points),
            "dropped": dropped,
            "components": sorted(parts),
        }
        io.atomic_write_json(
            io.fragment_path(self.root, frame.scene_index, frame.frame_index),
            fragment,
            durable=True,
        )

    def finalize(self) -> dict[str, int]:
        """Join every scene's parts into its segment files; counts of segments, frames, points kept and
        points dropped by the range image (a third point in a pixel)."""
        pa, pq = _pa()
        by_scene: dict[int, list[dict]] = defaultdict(list)
        for p in io.fragment_paths(self.root):
            frag = load_fragment(p)
            by_scene[frag["scene_index"]].append(frag)
        for s, frags in sorted(by_scene.items()):
            frags.sort(key=lambda f: f["frame_index"])
            for component in (*FRAME_COMPONENTS, *SEGMENT_COMPONENTS):
                paths = [self._part(component, s, f["frame_index"]) for f in frags]
                paths = [p for p in paths if component in frags[0]["components"] and p.exists()]
                if not paths:
                    continue
                if component in SEGMENT_COMPONENTS:
                    paths = paths[:1]
                table = pa.concat_tables([pq.read_table(p) for p in paths])
                out = self.root / "training" / component / f"{frags[0]['segment']}.parquet"
                io.atomic_write_bytes(out, table_bytes(table))
        frags = [f for fs in by_scene.values() for f in fs]
        dropped = sum(f["dropped"] for f in frags)
        return {
            "segments": len(by_scene),
            "frames": len(frags),
            "points": sum(f["points"] for f in frags) - dropped,
            "points_dropped": dropped,
        }


_FRAGMENT_FIELDS = {"scene_index": int, "frame_index": int, "segment": str, "timestamp_micros": int,
                    "points": int, "dropped": int, "components": list}  # fmt: skip


def load_fragment(path: Path) -> dict:
    """A frame fragment of :meth:`WaymoWriter.write_frame`, checked for the fields
    :meth:`~WaymoWriter.finalize` reads; :class:`UserError` naming the file and field otherwise."""
    frag = io.read_json(path, "frame fragment")
    io.check_fields(frag, _FRAGMENT_FIELDS, f"{path}")
    if not _SEGMENT_NAME.match(frag["segment"]):
        raise UserError(f"{path}: field 'segment' is {frag['segment']!r}, not a segment name")
    return frag


# ---------------------------------------------------------------- reader (real and sim)


def _split_folders(root: Path, split: str | None) -> list[Path]:
    """The split folders of ``root`` that hold a ``lidar/`` component (``root`` itself when it is one)."""
    if (root / "lidar").is_dir():
        return [root]
    names = [split] if split is not None else list(SPLITS)
    found = [root / s for s in names if (root / s / "lidar").is_dir()]
    if not found:
        what = f"{split}/lidar/" if split is not None else "training|validation|testing/lidar/"
        raise UserError(f"{root}: not a Waymo v2 corpus (no {what} component folder)")
    return found


class WaymoReader:
    """Frames of a Waymo v2 corpus (real or sim): one sample per frame of the LiDAR ``laser`` (TOP by
    default), labels the raw Waymo semantic classes where the frame has segmentation labels (None
    elsewhere).

    Options: ``split`` (one of training, validation, testing; default every split present),
    ``returns`` ((1, 2) by default: return 2 pixels as extra points after return 1; (1,) for the first
    only), ``laser`` (a ``LaserName`` id), ``labelled_only`` (True: only frames with segmentation labels;
    False: every frame; None, the default: True when any split read has a ``lidar_segmentation/``
    component, so that probing, finetuning and adaptation, which open a corpus without options, see
    labelled frames only; real Waymo labels about one frame in five), ``image_cache`` (the folder
    camera images are written to, see the module docstring).
    """

    label_space = "waymo"

    def __init__(
        self,
        root: str | Path,
        split: str | None = None,
        returns: Sequence[int] = (1, 2),
        laser: int = TOP,
        labelled_only: bool | None = None,
        image_cache: str | Path | None = None,
    ):
        self.root = Path(root)
        if not set(returns) <= {1, 2} or not returns:
            raise UserError(f"returns={list(returns)}: expected (1,) or (1, 2)")
        if laser not in LASER_NAMES or laser == 0:
            raise UserError(f"laser={laser}: expected a Waymo LaserName id 1-5 (1 = TOP)")
        self.returns, self.laser = tuple(sorted(returns)), laser
        self.lidar_channel = LASER_NAMES[laser]
        self._frames: list[tuple[Path, str, int]] = []
        folders = _split_folders(self.root, split)
        if labelled_only is None:
            labelled_only = any((folder / "lidar_segmentation").is_dir() for folder in folders)
        for folder in folders:
            for path in sorted((folder / "lidar").glob("*.parquet")):
                self._frames += self._index(folder, path.stem, labelled_only)
        if not self._frames:
            raise UserError(f"{self.root}: no {self.lidar_channel} LiDAR frames in any lidar/*.parquet")
        self.has_labels = any(
            (folder / "lidar_segmentation").is_dir() for folder in {f for f, _, _ in self._frames}
        )
        self._segment_cache: dict[tuple[Path, str], dict] = {}
        names = set()
        for folder, segment, _ in self._frames:
            names.update(self._segment(folder, segment)["cameras"])
        self.camera_channels = [CAMERA_NAMES.get(i, f"CAMERA_{i}") for i in sorted(names)]
        if image_cache is None:
            base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
            image_cache = (
                base / "tolid-sim" / "waymo" / hashlib.md5(str(self.root.resolve()).encode()).hexdigest()
            )
        self.image_cache = Path(image_cache)

    def _index(self, folder: Path, segment: str, labelled_only: bool) -> list[tuple[Path, str, int]]:
        """(split folder, segment, timestamp) of every frame of ``laser`` in the segment's lidar file."""
        keys = [f"{_KEY}frame_timestamp_micros", f"{_KEY}laser_name"]
        table = read_parquet(folder / "lidar" / f"{segment}.parquet", keys)
        ts = table.column(keys[0]).to_numpy()[table.column(keys[1]).to_numpy() == self.laser]
        if labelled_only:
            seg = folder / "lidar_segmentation" / f"{segment}.parquet"
            labelled = read_parquet(seg, keys) if seg.exists() else None
            have = set() if labelled is None else set(labelled.column(keys[0]).to_pylist())
            ts = [t for t in ts if t in have]
        return [(folder, segment, int(t)) for t in sorted(set(ts))]

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def scene_names(self) -> list[str]:
        return sorted({segment for _, segment, _ in self._frames})

    def _segment(self, folder: Path, segment: str) -> dict:
        """The segment's LiDAR calibration, vehicle poses by timestamp and camera calibrations by id."""
        key = (folder, segment)
        if key not in self._segment_cache:
            self._segment_cache[key] = {
                "lidar": self._lidar_calibration(folder / "lidar_calibration" / f"{segment}.parquet"),
                "poses": self._poses(folder / "vehicle_pose" / f"{segment}.parquet"),
                "cameras": self._camera_calibrations(folder / "camera_calibration" / f"{segment}.parquet"),
            }
        return self._segment_cache[key]

    def _lidar_calibration(self, path: Path) -> dict:
        cols = [f"{_KEY}laser_name", f"{_CALIB}extrinsic.transform", f"{_CALIB}beam_inclination.min",
                f"{_CALIB}beam_inclination.max"]  # fmt: skip
        table = read_parquet(path, None)
        for c in cols:
            if c not in table.column_names:
                raise UserError(f"{path}: column {c!r} missing")
        rows = [i for i, n in enumerate(table.column(cols[0]).to_pylist()) if n == self.laser]
        if not rows:
            raise UserError(f"{path}: no calibration of laser {self.lidar_channel} ({self.laser})")
        i = rows[0]
        values_col = f"{_CALIB}beam_inclination.values"
        has_values = values_col in table.column_names and table.column(values_col)[i].is_valid
        values = _array(table, values_col, i, path, np.float64) if has_values else None
        lo = float(_cell(table, cols[2], i, path).as_py())
        hi = float(_cell(table, cols[3], i, path).as_py())
        return {"extrinsic": _transform(table, cols[1], i, path), "values": values, "min": lo, "max": hi,
                "path": path}  # fmt: skip

    def _poses(self, path: Path) -> dict[int, np.ndarray]:
        table = read_parquet(path, [f"{_KEY}frame_timestamp_micros", _POSE])
        stamps = table.column(f"{_KEY}frame_timestamp_micros").to_pylist()
        return {int(t): _transform(table, _POSE, i, path) for i, t in enumerate(stamps)}

    def _camera_calibrations(self, path: Path) -> dict[int, dict]:
        if not path.exists():
            return {}
        names = ("f_u", "f_v", "c_u", "c_v")
        cols = [f"{_KEY}camera_name", f"{_CAMCAL}extrinsic.transform", f"{_CAMCAL}width", f"{_CAMCAL}height"]
        table = read_parquet(path, [*cols, *(f"{_CAMCAL}intrinsic.{n}" for n in names)])
        out = {}
        for i, cam in enumerate(table.column(cols[0]).to_pylist()):
            f_u, f_v, c_u, c_v = (
                float(_cell(table, f"{_CAMCAL}intrinsic.{n}", i, path).as_py()) for n in names
            )
            size = (int(_cell(table, cols[2], i, path).as_py()), int(_cell(table, cols[3], i, path).as_py()))
            if min(size) <= 0 or min(f_u, f_v) <= 0:
                raise UserError(f"{path}: row {i}: camera {cam} has size {size} and focal ({f_u}, {f_v})")
            T_ego_from_cam = _transform(table, cols[1], i, path) @ T_WAYMOCAM_FROM_OPENCV
            out[int(cam)] = {"K": intrinsic_matrix(f_u, f_v, c_u, c_v), "size": size, "T": T_ego_from_cam}
        return out

    def _rows(self, folder: Path, component: str, segment: str, ts: int, columns: list[str] | None) -> Any:
        """The rows of ``component`` of frame ``ts`` (and this laser for the LiDAR components)."""
        filters = [(f"{_KEY}frame_timestamp_micros", "=", ts)]
        if component.startswith("lidar"):
            filters.append((f"{_KEY}laser_name", "=", self.laser))
        return read_parquet(folder / component / f"{segment}.parquet", columns, filters)

    def _return_columns(self, path: Path, prefix: str) -> list[str]:
        """The ``values`` and ``shape`` columns of the chosen returns that ``path`` has (return 2 may be
        absent), after ``range_image_return1``'s, which must be there."""
        names = set(_schema_names(path))
        wanted = [
            f"{prefix}range_image_return{k}.{part}" for k in self.returns for part in ("values", "shape")
        ]
        return [c for c in wanted if c in names or "return1" in c]

    def _returns(self, folder: Path, segment: str, ts: int) -> tuple[list, list, Path, Path]:
        """(range images, segmentation images or None) of the frame's chosen returns and their files."""
        path = folder / "lidar" / f"{segment}.parquet"
        table = self._rows(folder, "lidar", segment, ts, self._return_columns(path, _LIDAR))
        if table.num_rows == 0:
            raise UserError(f"{path}: no row of frame {ts} laser {self.laser}")
        images = [
            _image(table, f"{_LIDAR}range_image_return{k}", 0, path, 4, np.float32) for k in self.returns
        ]
        if images[0] is None:
            raise UserError(f"{path}: frame {ts} laser {self.laser}: range_image_return1 is null")
        seg_path = folder / "lidar_segmentation" / f"{segment}.parquet"
        labels: list = [None] * len(images)
        if seg_path.exists():
            seg = self._rows(folder, "lidar_segmentation", segment, ts, self._return_columns(seg_path, _SEG))
            if seg.num_rows:
                labels = [
                    _image(seg, f"{_SEG}range_image_return{k}", 0, seg_path, 2, np.int64)
                    for k in self.returns
                ]
        for img, lab in zip(images, labels, strict=True):
            if img is not None and lab is not None and lab.shape[:2] != img.shape[:2]:
                raise UserError(
                    f"{seg_path}: frame {ts}: labels {lab.shape[:2]} for a range image {img.shape[:2]}"
                )
        return images, labels, path, seg_path

    def _points(
        self, index: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(points in the LiDAR frame, intensity, ring (row), labels, instances) of frame ``index``."""
        folder, segment, ts = self._frames[index]
        calib = self._segment(folder, segment)["lidar"]
        images, labels, path, seg_path = self._returns(folder, segment, ts)
        H = images[0].shape[0]
        if calib["values"] is not None and len(calib["values"]) != H:
            raise UserError(
                f"{calib['path']}: {len(calib['values'])} beam inclinations for {H} rows in {path}"
            )
        inclination = row_inclinations(H, calib["values"], calib["min"], calib["max"])
        pts, inten, ring, sem, inst = [], [], [], [], []
        for img, lab in zip(images, labels, strict=True):
            if img is None:
                continue
            if img.shape[0] != H:
                raise UserError(f"{path}: frame {ts}: the returns have {H} and {img.shape[0]} rows")
            mask = img[..., 0] > 0
            pts.append(range_image_points(img[..., 0], inclination, calib["extrinsic"])[mask])
            inten.append(img[..., 1][mask])
            ring.append(np.nonzero(mask)[0])
            if lab is not None:
                sem.append(lab[..., 1][mask])
                inst.append(lab[..., 0][mask])
        has_labels = len(sem) == len(pts)
        raw = np.concatenate(sem) if has_labels else None
        if raw is not None and ((raw < 0) | (raw > 22)).any():
            bad = int(raw[(raw < 0) | (raw > 22)][0])
            raise UserError(f"{seg_path}: frame {ts}: semantic class {bad} is not a Waymo class (0-22)")
        return (
            np.concatenate(pts).astype(np.float32),
            np.concatenate(inten).astype(np.float32),
            np.concatenate(ring),
            raw,
            np.concatenate(inst) if has_labels else None,
        )

    def sample(self, index: int, load_points: bool = True) -> Sample:
        folder, segment, ts = self._frames[index]
        seg = self._segment(folder, segment)
        if ts not in seg["poses"]:
            raise UserError(f"{folder / 'vehicle_pose' / segment}.parquet: no pose of frame {ts}")
        points = intensity = ring = labels = None
        if load_points:
            points, intensity, ring, labels, _ = self._points(index)
        lidar = LidarFrame(
            channel=self.lidar_channel,
            points=points,
            intensity=intensity,
            ring=ring,
            labels=labels,
            T_ego_from_lidar=seg["lidar"]["extrinsic"],
            T_world_from_ego=seg["poses"][ts],
            timestamp=ts * 1e-6,
            path=folder / "lidar" / f"{segment}.parquet",
        )
        return Sample(
            token=f"{segment}/{ts}", scene=segment, lidar=lidar, cameras=self._views(folder, segment, ts)
        )

    def instances(self, index: int) -> np.ndarray:
        """(N,) instance ids of frame ``index`` (channel 0 of the segmentation; 0 where unlabelled)."""
        points, _, _, _, inst = self._points(index)
        return inst if inst is not None else np.zeros(len(points), dtype=np.int64)

    def _views(self, folder: Path, segment: str, ts: int) -> list[CameraView]:
        """The frame's camera views, each image written once to the image cache."""
        calibs = self._segment(folder, segment)["cameras"]
        if not calibs:
            return []
        path = folder / "camera_image" / f"{segment}.parquet"
        cols = [f"{_KEY}camera_name", f"{_CAM}image", f"{_CAM}pose.transform", f"{_CAM}pose_timestamp"]
        table = self._rows(folder, "camera_image", segment, ts, cols)
        views = []
        for i, cam in enumerate(table.column(cols[0]).to_pylist()):
            if cam not in calibs:
                raise UserError(f"{path}: frame {ts}: camera {cam} has no row in camera_calibration")
            channel = CAMERA_NAMES.get(cam, f"CAMERA_{cam}")
            image_path = self.image_cache / folder.name / segment / f"{ts}_{channel}.jpg"
            data = _cell(table, cols[1], i, path).as_py()
            if not image_path.is_file() or image_path.read_bytes() != data:
                io.atomic_write_bytes(image_path, data)
            c = calibs[cam]
            views.append(
                CameraView(
                    channel=channel,
                    image_path=image_path,
                    size=c["size"],
                    K=c["K"],
                    T_ego_from_cam=c["T"],
                    T_world_from_ego=_transform(table, cols[2], i, path),
                    timestamp=float(_cell(table, cols[3], i, path).as_py()),
                )
            )
        return sorted(views, key=lambda v: self.camera_channels.index(v.channel))


# ---------------------------------------------------------------- verifier, record


def verify_waymo(
    root: Path,
    consistency: bool = True,
    max_samples: int | None = None,
    *,
    thresholds: Thresholds | None = None,
) -> VerifyReport:
    """``tolid-sim verify`` of a Waymo v2 corpus: every LiDAR frame reads (range images, calibration,
    pose, labels that fit, camera rows with a calibration). The layout keeps no camera ground truth, so
    there is no consistency check and ``consistency``, ``max_samples`` and ``thresholds`` are not used.
    :class:`UserError` when ``root`` holds no ``<split>/lidar/`` folder."""
    report = VerifyReport(root, "waymo")
    with tempfile.TemporaryDirectory() as images:
        try:
            reader = WaymoReader(root, image_cache=images)
        except UserError as err:
            if "not a Waymo v2 corpus" in str(err):
                raise
            report.problem("corpus", str(err))
            return report
        _verify_frames(report, reader)
    return report


def _verify_frames(report: VerifyReport, reader: WaymoReader) -> None:
    """Read every frame of ``reader`` (points, labels, camera images); problems and counts into ``report``."""
    n_points = n_labelled = 0
    for i in range(len(reader)):
        try:
            sample = reader.sample(i)
        except UserError as err:
            report.problem(f"frame {reader._frames[i][1]}/{reader._frames[i][2]}", str(err))
            continue
        n_points += len(sample.lidar.points)
        n_labelled += sample.lidar.labels is not None
    report.counts = {"segments": len(reader.scene_names), "frames": len(reader), "labelled": n_labelled,
                     "points": n_points}  # fmt: skip


def make_writer(args: WriterArgs) -> WaymoWriter:
    """The Waymo writer of one rig's corpus folder (the rig's beam table, JPEG quality, intensity scale)."""
    return WaymoWriter(args.root, args.rig_name, args.jpeg_quality, args.intensity_scale, args.rig)


def is_waymo(root: Path) -> bool:
    """Whether ``root`` has the Waymo v2 layout (a ``<split>/lidar/`` folder or a ``lidar/`` folder with a
    ``lidar_calibration/`` beside it)."""
    if (root / "lidar").is_dir() and (root / "lidar_calibration").is_dir():
        return True
    return any((root / s / "lidar").is_dir() for s in SPLITS)


FORMAT = CorpusFormat(
    name="waymo",
    labels=LABELS,
    make_writer=make_writer,
    open_reader=WaymoReader,
    verify=verify_waymo,
    load_fragment=load_fragment,
    layout=(".frames", ".parts", "training"),
    detect=is_waymo,
)
"""The Waymo v2 format record (:mod:`tolid_sim.formats.registry`)."""
