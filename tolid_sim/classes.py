"""The sim taxonomy and its maps to nuScenes lidarseg, SemanticKITTI and the shared-10 DA classes.

Every geom of a scene carries one sim class id (``SIM_CLASSES[i].id == i``). Corpus writers store labels
in the target dataset's raw label space (nuScenes 32 lidarseg categories, SemanticKITTI raw ids); the
trainer maps raw labels to a training class set (nuScenes-16, SemanticKITTI-19, shared-10) with
:func:`label_map`, so real and synthetic corpora go through exactly the same tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

IGNORE_INDEX = 255
"""Training label of points that carry no class of the chosen class set."""

# nuScenes lidarseg raw categories: (index, name), as in the devkit's category table.
NUSCENES_CATEGORIES: tuple[tuple[int, str], ...] = (
    (0, "noise"),
    (1, "animal"),
    (2, "human.pedestrian.adult"),
    (3, "human.pedestrian.child"),
    (4, "human.pedestrian.construction_worker"),
    (5, "human.pedestrian.personal_mobility"),
    (6, "human.pedestrian.police_officer"),
    (7, "human.pedestrian.stroller"),
    (8, "human.pedestrian.wheelchair"),
    (9, "movable_object.barrier"),
    (10, "movable_object.debris"),
    (11, "movable_object.pushable_pullable"),
    (12, "movable_object.trafficcone"),
    (13, "static_object.bicycle_rack"),
    (14, "vehicle.bicycle"),
    (15, "vehicle.bus.bendy"),
    (16, "vehicle.bus.rigid"),
    (17, "vehicle.car"),
    (18, "vehicle.construction"),
    (19, "vehicle.emergency.ambulance"),
    (20, "vehicle.emergency.police"),
    (21, "vehicle.motorcycle"),
    (22, "vehicle.trailer"),
    (23, "vehicle.truck"),
    (24, "flat.driveable_surface"),
    (25, "flat.other"),
    (26, "flat.sidewalk"),
    (27, "flat.terrain"),
    (28, "static.manmade"),
    (29, "static.other"),
    (30, "static.vegetation"),
    (31, "vehicle.ego"),
)
NUSCENES_INDEX: dict[str, int] = {name: idx for idx, name in NUSCENES_CATEGORIES}

# nuScenes lidarseg 16 training classes (1-based; 0 = ignore) and the raw categories merged into each.
NUSCENES16: tuple[str, ...] = (
    "barrier", "bicycle", "bus", "car", "construction_vehicle", "motorcycle", "pedestrian",
    "traffic_cone", "trailer", "truck", "driveable_surface", "other_flat", "sidewalk", "terrain",
    "manmade", "vegetation",
)  # fmt: skip
_NUSCENES16_FROM_RAW: dict[int, str] = {
    9: "barrier", 14: "bicycle", 15: "bus", 16: "bus", 17: "car", 18: "construction_vehicle",
    21: "motorcycle", 2: "pedestrian", 3: "pedestrian", 4: "pedestrian", 6: "pedestrian",
    12: "traffic_cone", 22: "trailer", 23: "truck", 24: "driveable_surface", 25: "other_flat",
    26: "sidewalk", 27: "terrain", 28: "manmade", 30: "vegetation",
}  # fmt: skip

# SemanticKITTI raw ids (semantic-kitti.yaml) and the 19 training classes (learning_map).
SEMANTICKITTI_RAW: dict[int, str] = {
    0: "unlabeled", 1: "outlier", 10: "car", 11: "bicycle", 13: "bus", 15: "motorcycle",
    16: "on-rails", 18: "truck", 20: "other-vehicle", 30: "person", 31: "bicyclist",
    32: "motorcyclist", 40: "road", 44: "parking", 48: "sidewalk", 49: "other-ground",
    50: "building", 51: "fence", 52: "other-structure", 60: "lane-marking", 70: "vegetation",
    71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign", 99: "other-object",
}  # fmt: skip
SEMANTICKITTI19: tuple[str, ...] = (
    "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist", "motorcyclist",
    "road", "parking", "sidewalk", "other-ground", "building", "fence", "vegetation", "trunk",
    "terrain", "pole", "traffic-sign",
)  # fmt: skip
_SEMANTICKITTI19_FROM_RAW: dict[int, str] = {
    10: "car", 11: "bicycle", 13: "other-vehicle", 15: "motorcycle", 16: "other-vehicle",
    18: "truck", 20: "other-vehicle", 30: "person", 31: "bicyclist", 32: "motorcyclist",
    40: "road", 44: "parking", 48: "sidewalk", 49: "other-ground", 50: "building", 51: "fence",
    60: "road", 70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign",
}  # fmt: skip

# Shared classes of nuScenes / SemanticKITTI / Waymo for cross-sensor domain adaptation (1-based).
SHARED10: tuple[str, ...] = (
    "car", "bicycle", "motorcycle", "truck", "other-vehicle", "pedestrian", "driveable_surface",
    "sidewalk", "terrain", "vegetation",
)  # fmt: skip
_SHARED10_FROM_NUSCENES16: dict[str, str] = {
    "car": "car", "bicycle": "bicycle", "motorcycle": "motorcycle", "truck": "truck",
    "bus": "other-vehicle", "construction_vehicle": "other-vehicle", "trailer": "other-vehicle",
    "pedestrian": "pedestrian", "driveable_surface": "driveable_surface", "sidewalk": "sidewalk",
    "terrain": "terrain", "vegetation": "vegetation",
}  # fmt: skip
_SHARED10_FROM_SEMANTICKITTI19: dict[str, str] = {
    "car": "car", "bicycle": "bicycle", "bicyclist": "bicycle", "motorcycle": "motorcycle",
    "motorcyclist": "motorcycle", "truck": "truck", "other-vehicle": "other-vehicle",
    "person": "pedestrian", "road": "driveable_surface", "parking": "driveable_surface",
    "sidewalk": "sidewalk", "terrain": "terrain", "vegetation": "vegetation", "trunk": "vegetation",
}  # fmt: skip


@dataclass(frozen=True)
class SimClass:
    """One class of the sim taxonomy and where it lands in each dataset's raw label space."""

    id: int
    name: str
    nuscenes: str  # nuScenes lidarseg category name
    semantickitti: int  # SemanticKITTI raw id
    color: tuple[int, int, int]  # RGB for previews
    thing: bool  # a countable object (gets instance ids and 3D boxes)


SIM_CLASSES: tuple[SimClass, ...] = (
    SimClass(0, "unlabeled", "noise", 0, (0, 0, 0), False),
    SimClass(1, "car", "vehicle.car", 10, (100, 150, 245), True),
    SimClass(2, "truck", "vehicle.truck", 18, (80, 30, 180), True),
    SimClass(3, "bus", "vehicle.bus.rigid", 13, (100, 80, 250), True),
    SimClass(4, "trailer", "vehicle.trailer", 20, (255, 200, 100), True),
    SimClass(5, "construction_vehicle", "vehicle.construction", 20, (233, 150, 70), True),
    SimClass(6, "motorcycle", "vehicle.motorcycle", 15, (30, 60, 150), True),
    SimClass(7, "bicycle", "vehicle.bicycle", 11, (100, 230, 245), True),
    SimClass(8, "pedestrian", "human.pedestrian.adult", 30, (255, 30, 30), True),
    # nuScenes labels a rider as part of the bicycle / motorcycle; SemanticKITTI has rider classes.
    SimClass(9, "cyclist", "vehicle.bicycle", 31, (255, 40, 200), True),
    SimClass(10, "motorcyclist", "vehicle.motorcycle", 32, (150, 30, 90), True),
    SimClass(11, "road", "flat.driveable_surface", 40, (255, 0, 255), False),
    SimClass(12, "lane_marking", "flat.driveable_surface", 60, (255, 240, 150), False),
    SimClass(13, "parking", "flat.driveable_surface", 44, (255, 150, 255), False),
    SimClass(14, "sidewalk", "flat.sidewalk", 48, (75, 0, 75), False),
    SimClass(15, "curb", "flat.sidewalk", 48, (120, 60, 120), False),
    SimClass(16, "other_ground", "flat.other", 49, (175, 0, 75), False),
    SimClass(17, "terrain", "flat.terrain", 72, (150, 240, 80), False),
    SimClass(18, "building", "static.manmade", 50, (255, 200, 0), False),
    SimClass(19, "wall", "static.manmade", 50, (200, 160, 40), False),
    SimClass(20, "fence", "static.manmade", 51, (255, 120, 50), False),
    SimClass(21, "barrier", "movable_object.barrier", 51, (112, 128, 144), True),
    SimClass(22, "pole", "static.manmade", 80, (255, 240, 150), False),
    SimClass(23, "traffic_sign", "static.manmade", 81, (255, 0, 0), False),
    SimClass(24, "traffic_cone", "movable_object.trafficcone", 99, (47, 79, 79), True),
    SimClass(25, "vegetation", "static.vegetation", 70, (0, 175, 0), False),
    SimClass(26, "trunk", "static.vegetation", 71, (135, 60, 0), False),
    SimClass(27, "ego", "vehicle.ego", 0, (255, 255, 255), False),
)
SIM_INDEX: dict[str, int] = {c.name: c.id for c in SIM_CLASSES}
CLASS_SETS: dict[str, tuple[str, ...]] = {
    "nuscenes16": NUSCENES16,
    "semantickitti19": SEMANTICKITTI19,
    "shared10": SHARED10,
}
RAW_SPACES = ("nuscenes", "semantickitti")


def sim_class_id(name: str) -> int:
    """Sim class id of ``name``; ValueError listing the valid names if unknown."""
    try:
        return SIM_INDEX[name]
    except KeyError:
        raise ValueError(f"unknown class {name!r}; expected one of: {', '.join(SIM_INDEX)}") from None


def sim_to_raw(space: str) -> np.ndarray:
    """(n_sim,) int array: sim class id -> raw label of ``space`` ('nuscenes' or 'semantickitti')."""
    if space == "nuscenes":
        return np.array([NUSCENES_INDEX[c.nuscenes] for c in SIM_CLASSES], dtype=np.int64)
    if space == "semantickitti":
        return np.array([c.semantickitti for c in SIM_CLASSES], dtype=np.int64)
    raise ValueError(f"unknown raw label space {space!r}; expected one of {RAW_SPACES}")


def _raw_to_name(space: str, class_set: str) -> dict[int, str]:
    if space == "nuscenes":
        to16 = _NUSCENES16_FROM_RAW
        if class_set == "nuscenes16":
            return dict(to16)
        if class_set == "shared10":
            return {
                r: _SHARED10_FROM_NUSCENES16[n] for r, n in to16.items() if n in _SHARED10_FROM_NUSCENES16
            }
    elif space == "semantickitti":
        to19 = _SEMANTICKITTI19_FROM_RAW
        if class_set == "semantickitti19":
            return dict(to19)
        if class_set == "shared10":
            return {
                r: _SHARED10_FROM_SEMANTICKITTI19[n]
                for r, n in to19.items()
                if n in _SHARED10_FROM_SEMANTICKITTI19
            }
    else:
        raise ValueError(f"unknown raw label space {space!r}; expected one of {RAW_SPACES}")
    if class_set not in CLASS_SETS:
        raise ValueError(f"unknown class set {class_set!r}; expected one of {', '.join(CLASS_SETS)}")
    raise ValueError(
        f"a {space} corpus cannot be mapped to {class_set}; use "
        f"{'nuscenes16' if space == 'nuscenes' else 'semantickitti19'} or shared10"
    )


@cache
def label_map(space: str, class_set: str) -> np.ndarray:
    """(65536,) uint8 lookup: raw label of ``space`` -> 0-based training class, IGNORE_INDEX elsewhere.

    Training classes are 0-based (the 1-based dataset numbering minus one), so a head has exactly
    ``len(CLASS_SETS[class_set])`` outputs.
    """
    names = CLASS_SETS.get(class_set)
    raw_to_name = _raw_to_name(space, class_set)
    assert names is not None
    lut = np.full(65536, IGNORE_INDEX, dtype=np.uint8)
    for raw, name in raw_to_name.items():
        lut[raw] = names.index(name)
    lut.flags.writeable = False
    return lut


def sim_label_map(class_set: str, space: str | None = None) -> np.ndarray:
    """(n_sim,) uint8: sim class id -> 0-based training class of ``class_set`` through ``space``.

    ``space`` defaults to the dataset the class set comes from (nuScenes for shared10).
    """
    if space is None:
        space = "semantickitti" if class_set == "semantickitti19" else "nuscenes"
    return label_map(space, class_set)[sim_to_raw(space)]
