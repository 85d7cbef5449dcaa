"""Choosing a ray-casting backend: ``embree`` (default where embreex is installed) or ``mujoco``."""

from __future__ import annotations

import os
import weakref

from ..scene.core import CompiledScene
from .errors import BackendUnavailable
from .rays import RayCaster

BACKENDS = ("embree", "mujoco")


def embree_available() -> bool:
    from .embree_backend import HAVE_EMBREE

    return HAVE_EMBREE


def default_backend() -> str:
    """``embree`` where embreex imports, else ``mujoco``."""
    return "embree" if embree_available() else "mujoco"


def default_threads() -> int:
    """Threads used when none are asked for: every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def make_backend(name: str | None, compiled_scene: CompiledScene, threads: int | None = None) -> RayCaster:
    """A prepared :class:`RayCaster` named ``name`` (None: :func:`default_backend`) over ``compiled_scene``,
    tracing with ``threads`` threads (None: :func:`default_threads`; pass 1 in multi-process workers).

    ``embree``: Embree on the triangulated scene (curved primitives within ``meshes.sag_bound``);
    ``mujoco``: ``mj_multiRay``, exact on primitives but O(n_geoms) per ray (≈30 µs a ray on ``urban``).
    Preparing costs ~2 s for ``embree`` on ``urban`` (triangulation and BVH); do it once per scene.
    A scene with transmissive geoms (``geom_transmission`` > 0) costs more per sweep, as both backends
    also find the first opaque hit behind them (``SweepHits.dist_behind``): ``embree`` finds the first
    hit in one scene of all triangles and re-traces the opaque scene only for the rays (~2 % on
    ``urban``) whose first hit is transmissive (a sweep's casts about 10 % dearer than without glass,
    and the opaque scene a second BVH in memory), ``mujoco`` casts every column twice; per-ray origin
    offsets cost ``embree`` nothing measurable. Mirror geoms (``cast_sweep(rays, mirror)``: a wet road)
    make both cast the reflected rays of the first hits on them (``SweepHits.*_mirror``): ``embree`` in
    one trace per scene (static, movers, ego), ``mujoco`` one ``mj_ray`` each; on ``urban`` (seed 0) with
    the ``semantickitti`` LiDAR and the road geoms as mirrors (42 % of the rays end on the road) a
    sweep's casts cost ``embree`` 1.6x and ``mujoco`` 1.1x those without mirrors (one thread, CPU time).
    Unknown names raise :class:`BackendUnavailable` (a :class:`~tolid_sim.errors.UserError`)."""
    name = default_backend() if name is None else str(name).strip().lower()
    threads = default_threads() if threads is None else int(threads)
    if name == "embree":
        from .embree_backend import EmbreeBackend

        backend: RayCaster = EmbreeBackend(threads)
    elif name == "mujoco":
        from .mujoco_backend import MujocoBackend

        backend = MujocoBackend(threads)
    else:
        raise BackendUnavailable(f"unknown LiDAR backend {name!r}; choose one of {', '.join(BACKENDS)}")
    backend.prepare(compiled_scene)
    return backend


_CACHE: weakref.WeakKeyDictionary[CompiledScene, dict[tuple[str, int], RayCaster]] = (
    weakref.WeakKeyDictionary()
)


def cached_backend(name: str | None, compiled_scene: CompiledScene, threads: int | None = None) -> RayCaster:
    """Like :func:`make_backend` but prepared once per compiled scene, name and thread count."""
    name = default_backend() if name is None else str(name).strip().lower()
    threads = default_threads() if threads is None else int(threads)
    per_scene = _CACHE.setdefault(compiled_scene, {})
    key = (name, threads)
    if key not in per_scene:
        per_scene[key] = make_backend(name, compiled_scene, threads)
    return per_scene[key]
