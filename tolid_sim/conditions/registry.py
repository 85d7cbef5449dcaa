"""The eight Robo3D conditions, three severities each, as named physical parameter sets.

Robo3D (Kong et al., "Robo3D: Towards Robust and Reliable 3D Perception against Corruptions", ICCV 2023;
github ldkong1205/Robo3D, ``create/{kitti_c,semantickitti_c,nuscenes_c}``) corrupts recorded scans after
the fact; here each condition is generated in the simulator, and Robo3D's per-severity settings are the
anchors. Each parameter below names the file or paper it comes from; "ours" marks a value Robo3D has no
counterpart for (it corrupts point clouds only, with no cameras and no scene). The physics that uses the
parameters lives with the stage it changes (LiDAR echoes: :mod:`tolid_sim.lidar.weather`; sensor faults:
:mod:`tolid_sim.conditions.faults`; the world: :mod:`tolid_sim.conditions.world`; cameras:
:mod:`tolid_sim.camera.conditions`). This module imports neither numpy nor MuJoCo.

Severity 1 = light, 2 = moderate, 3 = heavy (Robo3D's ``light``/``moderate``/``heavy`` folders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import UserError

SEVERITIES = (1, 2, 3)
SEVERITY_NAMES = {1: "light", 2: "moderate", 3: "heavy"}
CLEAN = "clean"
"""The name of the unconditioned capture (Robo3D's "clean" set) where a list of conditions is given."""


@dataclass(frozen=True)
class Condition:
    """One corruption: its name, what it does, and its parameters at each severity (``params[s - 1]``)."""

    name: str
    summary: str
    params: tuple[dict[str, float], dict[str, float], dict[str, float]]
    sources: tuple[str, ...]
    stages: tuple[str, ...]  # which stages it changes: "lidar", "world", "camera"


def _fog(alpha: float) -> dict[str, float]:
    mor = math.log(20.0) / alpha
    return {
        "extinction_per_m": alpha,
        "visibility_m": mor,
        "backscatter_per_m_sr": 0.046 / mor,
        "pulse_half_power_ns": 20.0,
        "overlap_start_m": 0.9,
        "overlap_full_m": 1.0,
    }


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition(
            "fog",
            "extinction of every echo at the visibility's coefficient, backscatter (soft-target) returns "
            "from the fog itself; cameras blended to the airlight by Koschmieder's law at the same "
            "visibility",
            (_fog(0.01), _fog(0.03), _fog(0.06)),
            (
                "Hahner et al., 'Fog Simulation on Real LiDAR Point Clouds for 3D Object Detection in "
                "Adverse Weather', ICCV 2021: attenuation alpha in {0, 0.005, 0.01, 0.02, 0.03, 0.06} /m "
                "(Robo3D create/*/fog/fog_simulation.py draws alpha from this set), MOR = ln(20)/alpha, "
                "backscatter beta = 0.046/MOR (fog_simulation.py ParameterSet), half-power pulse width "
                "tau_h 20 ns, receiver overlap r1 0.9 m / r2 1.0 m (ParameterSet defaults)",
                "severities: alpha 0.01 / 0.03 / 0.06 /m (MOR 300 / 100 / 50 m), ours, from Hahner's set; "
                "Robo3D instead scales beta 0.008 / 0.05 / 0.2 at a random alpha (fog.sh comments)",
            ),
            ("lidar", "camera"),
        ),
        Condition(
            "wet_ground",
            "a water film on the road: its diffuse echo falls by the film's Fresnel reflection, the "
            "specular part mirrors the beam onto objects (ghost points below the road plane); a darker, "
            "reflective road in the cameras",
            tuple(
                {"water_height_mm": h, "pavement_depth_mm": 1.2, "refractive_index": 1.33}
                for h in (0.2, 1.0, 1.2)
            ),  # type: ignore[arg-type]
            (
                "Hahner et al., 'LiDAR Snowfall Simulation for Robust 3D Object Detection', CVPR 2022 "
                "(wet ground model); Robo3D create/kitti_c/wet_ground/augmentation.py: water_height 0.2 / "
                "1.0 / 1.2 mm, pavement_depth 1.2 mm (covered share = clip(height / depth, 0, 1)), "
                "water refractive index 1.33 (phy_equations.py)",
            ),
            ("lidar", "world", "camera"),
        ),
        Condition(
            "snow",
            "falling snowflakes (Gunn-Marshall sizes) that occlude and return along each beam, snow on the "
            "ground; flakes in the cameras",
            (
                {"snowfall_rate_mm_h": 0.5, "terminal_velocity_m_s": 2.0, "ground_cover": 0.25},
                {"snowfall_rate_mm_h": 1.0, "terminal_velocity_m_s": 1.6, "ground_cover": 0.6},
                {"snowfall_rate_mm_h": 2.5, "terminal_velocity_m_s": 1.6, "ground_cover": 1.0},
            ),
            (
                "Hahner et al., 'LiDAR Snowfall Simulation for Robust 3D Object Detection', CVPR 2022; "
                "Robo3D create/kitti_c/snow/simulation.py: snowfall_rate 0.5 / 1.0 / 2.5 mm/h, "
                "terminal_velocity 2.0 / 1.6 / 1.6 m/s; Gunn & Marshall (1958) size distribution "
                "(snow/sampling.py)",
                "ground_cover 0.25 / 0.6 / 1.0 (share of the ground's echo and colour that is snow): ours",
            ),
            ("lidar", "world", "camera"),
        ),
        Condition(
            "motion_blur",
            "mount vibration: every sweep cast from a displaced sensor and every column from a jittered "
            "one while the points are reported in the nominal frame; camera exposure blur",
            tuple({"translation_std_m": s} for s in (0.04, 0.08, 0.10)),  # type: ignore[arg-type]
            (
                "Robo3D create/kitti_c/motion_blur/gen_motion_blur.py: trans_std 0.04 / 0.08 / 0.10 m "
                "(a whole-scan offset N(0, trans_std), per-point jitter N(0, 0.1 trans_std) in x, y and "
                "N(0, 0.05 trans_std) in z, clipped at 3 trans_std); here the jitter is per column, and "
                "nuScenes-C's light setting (gen_motion.py default, 0.2 m) is not used",
            ),
            ("lidar", "camera"),
        ),
        Condition(
            "beam_missing",
            "dead channels: a share of the LiDAR's lasers returns nothing for the whole corpus",
            tuple({"dead_fraction": f} for f in (0.25, 0.5, 0.75)),  # type: ignore[arg-type]
            (
                "Robo3D create/nuscenes_c/beam_missing/gen_beam_missing.py: 8 / 16 / 24 of 32 beams; "
                "create/kitti_c/beam_missing/gen_beam_missing.py: 16 / 32 / 48 of 64 (a quarter, half, "
                "three quarters); here drawn without replacement from every channel, once per corpus",
            ),
            ("lidar",),
        ),
        Condition(
            "crosstalk",
            "another LiDAR nearby: a share of the beams report its pulse instead of their echo, at a "
            "range uniform over the sensor's range window",
            tuple({"beam_fraction": f} for f in (0.006, 0.008, 0.010)),  # type: ignore[arg-type]
            (
                "Robo3D create/kitti_c/crosstalk/gen_crosstalk.py: 0.006 / 0.008 / 0.010 of the points "
                "(nuScenes-C's light setting, gen_crosstalk.py default 0.03, is not used)",
                "the uniform range: an interfering pulse arrives at a time uncorrelated with the sensor's "
                "own firing (ours)",
            ),
            ("lidar",),
        ),
        Condition(
            "incomplete_echo",
            "dark, low-reflectance paint on a share of the vehicles: their echoes fall below the detection "
            "threshold at range (the sensor's own drop model decides); the cameras show the dark paint",
            (
                {"dark_share": 0.75, "dark_reflectivity": 0.02},
                {"dark_share": 0.85, "dark_reflectivity": 0.02},
                {"dark_share": 0.95, "dark_reflectivity": 0.02},
            ),
            (
                "Robo3D create/nuscenes_c/incomplete_echo/gen_incomplete_echo.py: 75 / 85 / 95 % of the "
                "vehicle points dropped; here the same shares of the vehicles get paint of diffuse "
                "reflectivity 0.02 at the LiDAR's wavelength (carbon-black paint, approx.; ours) and the "
                "drop follows from the sensor's detection model",
            ),
            ("lidar", "world", "camera"),
        ),
        Condition(
            "cross_sensor",
            "a smaller sensor: a regular subset of the channels and half the columns",
            tuple({"keep_channel_fraction": k, "column_fraction": 0.5} for k in (0.75, 0.5, 0.25)),  # type: ignore[arg-type]
            (
                "Robo3D create/nuscenes_c/cross_sensor/gen_cross_sensor.py: 8 / 16 / 24 of 32 beams "
                "dropped in a regular pattern, then every second point (scan[::2]); kitti_c: 16 / 32 / 48 "
                "of 64",
            ),
            ("lidar",),
        ),
    )
}
"""Every condition by name, in Robo3D's order."""

MIN_CROSS_SENSOR_CHANNELS = 4
"""cross_sensor keeps at least this many channels (else the rig is already too small for it)."""


@dataclass(frozen=True, order=True)
class ConditionRef:
    """A condition at a severity, as written ``NAME:SEVERITY`` (``fog:2``)."""

    name: str
    severity: int

    def __str__(self) -> str:
        return f"{self.name}:{self.severity}"

    @property
    def slug(self) -> str:
        """``fog-2``: the suffix of the corpus folder captured under it."""
        return f"{self.name}-{self.severity}"

    @property
    def condition(self) -> Condition:
        return CONDITIONS[self.name]

    @property
    def params(self) -> dict[str, float]:
        """The parameters of this severity (a copy)."""
        return dict(CONDITIONS[self.name].params[self.severity - 1])

    def record(self) -> dict[str, Any]:
        """What the manifest records of it: name, severity, its severity name and parameters."""
        return {
            "name": self.name,
            "severity": self.severity,
            "level": SEVERITY_NAMES[self.severity],
            "params": self.params,
        }


def _names() -> str:
    return ", ".join(CONDITIONS)


def condition_ref(name: Any, severity: Any, where: str = "--condition") -> ConditionRef:
    """A checked :class:`ConditionRef`; :class:`UserError` naming ``where`` for an unknown name or a
    severity outside 1-3."""
    if not isinstance(name, str) or name not in CONDITIONS:
        raise UserError(f"{where}: unknown condition {name!r}; expected one of {_names()}")
    if isinstance(severity, bool) or not isinstance(severity, int) or severity not in SEVERITIES:
        raise UserError(
            f"{where}: severity {severity!r} of {name}: expected 1 (light), 2 (moderate) or 3 (heavy)"
        )
    return ConditionRef(name, severity)


def parse_condition(text: str, where: str = "--condition") -> ConditionRef:
    """``"fog:2"`` -> ``ConditionRef("fog", 2)``; one-line :class:`UserError` naming ``where`` otherwise."""
    name, sep, sev = str(text).strip().partition(":")
    if not sep:
        raise UserError(
            f"{where} {text!r}: expected NAME:SEVERITY, e.g. fog:2 (conditions: {_names()}; severities 1-3)"
        )
    try:
        severity = int(sev)
    except ValueError:
        raise UserError(
            f"{where} {text!r}: severity {sev!r} is not a whole number; expected 1 (light), 2 (moderate) "
            "or 3 (heavy)"
        ) from None
    return condition_ref(name.strip(), severity, where)


def parse_condition_levels(text: str, where: str = "--condition") -> list[ConditionRef]:
    """``"fog:1,2,3"`` -> the condition at each listed severity (the study's form); ``"fog:2"`` -> one."""
    name, sep, sevs = str(text).strip().partition(":")
    if not sep or not sevs:
        raise UserError(f"{where} {text!r}: expected NAME:SEVERITIES, e.g. fog:1,2,3 or snow:2")
    refs = [parse_condition(f"{name}:{s}", where) for s in sevs.split(",")]
    if len(set(refs)) != len(refs):
        raise UserError(f"{where} {text!r}: a severity is listed twice")
    return refs


def check_distinct(refs: list[ConditionRef], where: str = "conditions") -> None:
    """One severity per condition in one capture: two of the same name cannot both hold."""
    seen: dict[str, ConditionRef] = {}
    for r in refs:
        if r.name in seen:
            raise UserError(
                f"{where}: {seen[r.name]} and {r} both given; a capture has one severity per condition"
            )
        seen[r.name] = r


@dataclass(frozen=True)
class ConditionSet:
    """The conditions of one capture, by name (at most one severity each)."""

    refs: tuple[ConditionRef, ...] = ()
    _by_name: dict[str, ConditionRef] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_distinct(list(self.refs))
        self._by_name.update({r.name: r for r in self.refs})

    def __bool__(self) -> bool:
        return bool(self.refs)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def get(self, name: str) -> dict[str, float] | None:
        """The parameters of condition ``name`` if it is part of this set, else None."""
        ref = self._by_name.get(name)
        return None if ref is None else ref.params

    def severity(self, name: str) -> int | None:
        ref = self._by_name.get(name)
        return None if ref is None else ref.severity

    def records(self) -> list[dict[str, Any]]:
        return [r.record() for r in self.refs]

    @property
    def slug(self) -> str:
        """``fog-2-snow-1`` (empty when clean): the suffix of a corpus folder captured under them."""
        return "-".join(r.slug for r in self.refs)
