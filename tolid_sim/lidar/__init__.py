"""LiDAR emulation: beam patterns, ray-casting backends (Embree, MuJoCo), realism, rolling sweeps.

Importing this package imports mujoco (the scene contract); :mod:`tolid_sim` itself does not.

    from tolid_sim.lidar import simulate_sweep
    sweep = simulate_sweep(compiled, data, rig.lidar, t_end=2.0, rng=np.random.default_rng(0))
"""

from __future__ import annotations

from .backends import BACKENDS, cached_backend, default_backend, embree_available, make_backend
from .errors import BackendUnavailable, LidarError
from .pattern import BeamPattern, beam_pattern
from .rays import RayCaster, RayHits, SweepHits, SweepRays
from .sweep import LidarSweep, simulate_sweep

__all__ = [
    "BACKENDS",
    "BackendUnavailable",
    "BeamPattern",
    "LidarError",
    "LidarSweep",
    "RayCaster",
    "RayHits",
    "SweepHits",
    "SweepRays",
    "beam_pattern",
    "cached_backend",
    "default_backend",
    "embree_available",
    "make_backend",
    "simulate_sweep",
]
