"""The sim taxonomy, the shared-10 DA classes, and the maps from raw labels to training class sets.

Every geom of a scene carries one sim class id (``SIM_CLASSES[i].id == i``). Corpus writers store labels
in the target dataset's raw label space (nuScenes 32 lidarseg categories, SemanticKITTI raw ids); the
trainer maps raw labels to a training class set (nuScenes-16, SemanticKITTI-19, shared-10) with
:func:`label_map`, so real and synthetic corpora go through exactly the same tables.

Each format's tables (its raw labels, the raw label of every sim class, its own class set and that set's
map to shared-10) live in its format module as a :class:`~tolid_sim.formats.record.LabelSpace`; a label
space is named after its format, and the functions here look it up in the format registry
(:mod:`tolid_sim.formats.registry`) when called. This module imports no format at import time, since the
format modules import it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .formats.record import LabelSpace

IGNORE_INDEX = 255
"""Training label of points that carry no class of the chosen class set."""

# Shared classes of nuScenes / SemanticKITTI / Waymo for cross-sensor domain adaptation (1-based).
SHARED10: tuple[str, ...] = (
    "car", "bicycle", "motorcycle", "truck", "other-vehicle", "pedestrian", "driveable_surface",
    "sidewalk", "terrain", "vegetation",
)  # fmt: skip


@dataclass(frozen=True)
class SimClass:
    """One class of the sim taxonomy (each format's ``LabelSpace.sim_to_raw`` says where it lands)."""

    id: int
    name: str
    color: tuple[int, int, int]  # RGB for previews
    thing: bool  # a countable object (gets instance ids and 3D boxes)


SIM_CLASSES: tuple[SimClass, ...] = (
    SimClass(0, "unlabeled", (0, 0, 0), False),
    SimClass(1, "car", (100, 150, 245), True),
    SimClass(2, "truck", (80, 30, 180), True),
    SimClass(3, "bus", (100, 80, 250), True),
    SimClass(4, "trailer", (255, 200, 100), True),
    SimClass(5, "construction_vehicle", (233, 150, 70), True),
    SimClass(6, "motorcycle", (30, 60, 150), True),
    SimClass(7, "bicycle", (100, 230, 245), True),
    SimClass(8, "pedestrian", (255, 30, 30), True),
    SimClass(9, "cyclist", (255, 40, 200), True),
    SimClass(10, "motorcyclist", (150, 30, 90), True),
    SimClass(11, "road", (255, 0, 255), False),
    SimClass(12, "lane_marking", (255, 240, 150), False),
    SimClass(13, "parking", (255, 150, 255), False),
    SimClass(14, "sidewalk", (75, 0, 75), False),
    SimClass(15, "curb", (120, 60, 120), False),
    SimClass(16, "other_ground", (175, 0, 75), False),
    SimClass(17, "terrain", (150, 240, 80), False),
    SimClass(18, "building", (255, 200, 0), False),
    SimClass(19, "wall", (200, 160, 40), False),
    SimClass(20, "fence", (255, 120, 50), False),
    SimClass(21, "barrier", (112, 128, 144), True),
    SimClass(22, "pole", (255, 240, 150), False),
    SimClass(23, "traffic_sign", (255, 0, 0), False),
    SimClass(24, "traffic_cone", (47, 79, 79), True),
    SimClass(25, "vegetation", (0, 175, 0), False),
    SimClass(26, "trunk", (135, 60, 0), False),
    SimClass(27, "ego", (255, 255, 255), False),
    # returns of no surface (adverse conditions, tolid_sim.conditions): fog droplets and snowflakes, and
    # spurious points (another LiDAR's pulses, mirror ghosts off a wet road); the datasets label both as
    # noise (nuScenes "noise", SemanticKITTI "outlier")
    SimClass(28, "weather", (190, 200, 255), False),
    SimClass(29, "noise", (128, 128, 128), False),
)
SIM_INDEX: dict[str, int] = {c.name: c.id for c in SIM_CLASSES}


def sim_class_id(name: str) -> int:
    """Sim class id of ``name``; ValueError listing the valid names if unknown."""
    try:
        return SIM_INDEX[name]
    except KeyError:
        raise ValueError(f"unknown class {name!r}; expected one of: {', '.join(SIM_INDEX)}") from None


class _ClassSets(Mapping[str, tuple[str, ...]]):
    """The training class sets by name, read from the format registry at each use: every format's own
    set (registry order), then ``shared10``; each maps to its class names in training order."""

    @staticmethod
    def _current() -> dict[str, tuple[str, ...]]:
        from .formats.registry import FORMATS

        own = {f.labels.class_set: f.labels.classes for f in FORMATS.values()}
        return {**own, "shared10": SHARED10}

    def __getitem__(self, name: str) -> tuple[str, ...]:
        return self._current()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._current())

    def __len__(self) -> int:
        return len(self._current())

    def __repr__(self) -> str:
        return f"CLASS_SETS({self._current()!r})"


CLASS_SETS: Mapping[str, tuple[str, ...]] = _ClassSets()
"""Every training class set by name (a read-only view of the format registry, see :class:`_ClassSets`)."""


def label_space(space: str) -> LabelSpace:
    """The raw label space ``space`` (a format name: 'nuscenes', 'semantickitti'); ``ValueError``
    listing the spaces otherwise."""
    from .formats.registry import FORMATS

    fmt = FORMATS.get(space)
    if fmt is None:
        raise ValueError(f"unknown raw label space {space!r}; expected one of {tuple(FORMATS)}")
    return fmt.labels


def sim_to_raw(space: str) -> np.ndarray:
    """(n_sim,) int64: sim class id -> raw label of ``space``; ``ValueError`` for an unknown space."""
    return label_space(space).sim_raw_ids()


def _raw_to_name(space: str, class_set: str) -> dict[int, str]:
    """Raw label of ``space`` -> class name of ``class_set`` (the space's own set, one of its
    ``other_sets`` or shared10);
    ``ValueError`` naming the space or the class set that does not fit."""
    labels = label_space(space)
    if class_set == labels.class_set:
        return dict(labels.raw_to_class)
    if class_set == "shared10":
        shared = labels.to_shared10
        return {r: shared[n] for r, n in labels.raw_to_class.items() if n in shared}
    if class_set in labels.other_sets:
        return dict(labels.other_sets[class_set])
    if class_set not in CLASS_SETS:
        raise ValueError(f"unknown class set {class_set!r}; expected one of {', '.join(CLASS_SETS)}")
    usable = ", ".join([labels.class_set, *labels.other_sets, "shared10"])
    raise ValueError(f"a {space} corpus cannot be mapped to {class_set}; use one of {usable}")


@cache
def label_map(space: str, class_set: str) -> np.ndarray:
    """(65536,) uint8 lookup: raw label of ``space`` -> 0-based training class, IGNORE_INDEX elsewhere.

    Training classes are 0-based (the 1-based dataset numbering minus one), so a head has exactly
    ``len(CLASS_SETS[class_set])`` outputs. ``ValueError`` for a space or class set that does not fit.
    """
    raw_to_name = _raw_to_name(space, class_set)
    names = CLASS_SETS[class_set]
    lut = np.full(65536, IGNORE_INDEX, dtype=np.uint8)
    for raw, name in raw_to_name.items():
        lut[raw] = names.index(name)
    lut.flags.writeable = False
    return lut


def sim_label_map(class_set: str, space: str | None = None) -> np.ndarray:
    """(n_sim,) uint8: sim class id -> 0-based training class of ``class_set`` through ``space``.

    ``space`` defaults to the format whose own class set it is, else the default format (nuScenes, for
    shared10).
    """
    if space is None:
        from .formats.registry import DEFAULT_FORMAT, FORMATS

        own = [f.name for f in FORMATS.values() if f.labels.class_set == class_set]
        space = own[0] if own else DEFAULT_FORMAT
    return label_map(space, class_set)[sim_to_raw(space)]
