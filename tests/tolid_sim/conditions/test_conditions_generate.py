"""Every condition at every severity through ``tolid-sim generate``: each of the 24 corpora passes
``verify``, and each shows its physical effect against the clean corpus of the same scene and seed,
beam by beam (the nuScenes rig stores every ray, in the same order in every corpus)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tolid_sim.classes import SIM_INDEX
from tolid_sim.conditions import CONDITIONS, SEVERITIES, ConditionRef
from tolid_sim.conditions.faults import cross_sensor_channels
from tolid_sim.formats.nuscenes import NuScenesReader, sim_points
from tolid_sim.generate import generate, make_job
from tolid_sim.spec import dump_rig, load_rig
from tolid_sim.testing import tiny_rig, write_small_recipe
from tolid_sim.verify import verify_corpus

PAIRS = [ConditionRef(n, s) for n in CONDITIONS for s in SEVERITIES]
VEHICLES = [SIM_INDEX[c] for c in ("car", "truck", "bus", "trailer", "construction_vehicle", "motorcycle",
                                   "bicycle", "cyclist", "motorcyclist")]  # fmt: skip


@pytest.fixture(scope="module")
def corpora(tmp_path_factory) -> Path:
    """The clean corpus and one per condition-severity of one small urban scene (nuScenes rig, two
    cameras at 1/10 scale), seed 4."""
    d = tmp_path_factory.mktemp("conditions")
    rig = d / "nuscenes.yaml"
    dump_rig(tiny_rig("nuscenes", cameras=2, camera_scale=0.1), rig)
    recipe = write_small_recipe(d)
    job = make_job([str(rig)], str(recipe), 1, 1, 4, conditions=[(), *((p,) for p in PAIRS)])
    generate(job, d / "out", workers=1, progress=False)
    return d / "out"


class Sweep:
    """One corpus' first sweep: points (N, 3) in the LiDAR frame, ring, sim class and surface code."""

    def __init__(self, root: Path) -> None:
        lidar = NuScenesReader(root).sample(0).lidar
        sim = sim_points(lidar)
        assert sim is not None
        self.points = lidar.points
        self.ring = lidar.ring
        self.cls = sim.arrays["sim_class"]
        self.surface = sim.arrays["surface"]
        self.returned = np.linalg.norm(self.points, axis=1) > 0
        self.range = np.linalg.norm(self.points, axis=1)
        self.T_ego_from_lidar = lidar.T_ego_from_lidar
        self.manifest = json.loads((root / "manifest.json").read_text())

    def z_ego(self) -> np.ndarray:
        return self.points @ self.T_ego_from_lidar[:3, :3].T[:, 2] + self.T_ego_from_lidar[2, 3]


def sweep(corpora: Path, ref: ConditionRef | None = None) -> Sweep:
    return Sweep(corpora / ("nuscenes" if ref is None else f"nuscenes-{ref.slug}"))


@pytest.mark.parametrize("ref", PAIRS, ids=str)
def test_every_condition_passes_verify(corpora, ref):
    report = verify_corpus(corpora / f"nuscenes-{ref.slug}")
    assert report.ok, report.text()
    assert report.consistency  # the consistency figures were computed, not skipped
    manifest = json.loads((corpora / f"nuscenes-{ref.slug}" / "manifest.json").read_text())
    assert manifest["conditions"] == [ref.record()]


def test_clean_corpus_passes_and_records_no_condition(corpora):
    assert verify_corpus(corpora / "nuscenes").ok
    assert "conditions" not in json.loads((corpora / "nuscenes" / "manifest.json").read_text())


def test_fog_loses_far_returns_and_returns_the_fog(corpora):
    clean = sweep(corpora)
    far = [int((s.returned & (s.range > 20) & (s.cls != SIM_INDEX["weather"])).sum())
           for s in (clean, *(sweep(corpora, ConditionRef("fog", k)) for k in SEVERITIES))]  # fmt: skip
    assert far[0] > far[1] > far[2] >= far[3]
    heavy = sweep(corpora, ConditionRef("fog", 3))
    fog = heavy.cls == SIM_INDEX["weather"]
    assert fog.sum() > 0.3 * heavy.returned.sum()
    assert np.median(heavy.range[fog]) < 8.0  # the near cluster of backscatter (~4.6 m)


def test_wet_ground_road_returns_fall_and_ghosts_lie_below_the_road(corpora):
    clean = sweep(corpora)
    wet = [sweep(corpora, ConditionRef("wet_ground", k)) for k in SEVERITIES]
    road = [int((s.cls == SIM_INDEX["road"]).sum()) for s in (clean, *wet)]
    assert road[0] >= road[1] > road[2] >= road[3]
    heavy = sweep(corpora, ConditionRef("wet_ground", 3))
    ghost = heavy.cls == SIM_INDEX["noise"]
    assert ghost.sum() > 0
    # a ghost lies below the wet surface that mirrored it: the road at z = 0 or a pavement a kerb higher
    z = heavy.z_ego()[ghost]
    assert (z < 0.2).all() and (z < -0.05).mean() > 0.85


def test_snow_returns_flakes_and_occludes(corpora):
    clean = sweep(corpora)
    for k in SEVERITIES:
        s = sweep(corpora, ConditionRef("snow", k))
        flakes = s.cls == SIM_INDEX["weather"]
        assert flakes.sum() > 0
        assert (s.surface[flakes] == 3).all()
    heavy = sweep(corpora, ConditionRef("snow", 3))
    far = lambda s: int((s.returned & (s.range > 20) & (s.cls != SIM_INDEX["weather"])).sum())  # noqa: E731
    assert far(heavy) < far(clean)


def test_motion_blur_moves_points_by_the_vibration(corpora):
    clean = sweep(corpora)
    for k in SEVERITIES:
        s = sweep(corpora, ConditionRef("motion_blur", k))
        both = clean.returned & s.returned & (clean.cls == s.cls) & (clean.cls != SIM_INDEX["ego"])
        moved = np.linalg.norm(s.points[both] - clean.points[both], axis=1)
        sigma = CONDITIONS["motion_blur"].params[k - 1]["translation_std_m"]
        assert np.median(moved) > 1e-3
        assert np.median(moved) < 3 * sigma * np.sqrt(3) + 0.1


def test_beam_missing_removes_exactly_the_dead_rings(corpora):
    clean = sweep(corpora)
    for k in SEVERITIES:
        s = sweep(corpora, ConditionRef("beam_missing", k))
        dead = s.manifest["dead_channels"]["LIDAR_TOP"]
        assert len(dead) == round(32 * CONDITIONS["beam_missing"].params[k - 1]["dead_fraction"])
        in_dead = np.isin(s.ring, dead)
        assert not s.returned[in_dead].any()
        np.testing.assert_array_equal(s.points[~in_dead], clean.points[~in_dead])  # the rest bit-identical


def test_crosstalk_count_range_and_nothing_else(corpora):
    clean = sweep(corpora)
    for k in SEVERITIES:
        s = sweep(corpora, ConditionRef("crosstalk", k))
        noise = s.cls == SIM_INDEX["noise"]
        assert noise.sum() == round(
            CONDITIONS["crosstalk"].params[k - 1]["beam_fraction"] * len(clean.points)
        )
        limits = load_rig("nuscenes").lidar.range_m
        assert ((s.range[noise] >= limits.min) & (s.range[noise] <= limits.max)).all()
        np.testing.assert_array_equal(s.points[~noise], clean.points[~noise])


def test_incomplete_echo_loses_vehicle_points_only(corpora):
    clean = sweep(corpora)
    vehicle = np.isin(clean.cls, VEHICLES)
    far, near = vehicle & (clean.range > 8.0), vehicle & (clean.range < 4.0)
    assert far.sum() > 50 and near.sum() > 50
    lost_far = []
    for k in SEVERITIES:
        s = sweep(corpora, ConditionRef("incomplete_echo", k))
        kept = np.isin(s.cls, VEHICLES)
        lost_far.append(1 - (far & kept).sum() / far.sum())
        assert (near & kept).sum() > 0.9 * near.sum()  # dark paint 0.02 still echoes at 2-4 m
        other = ~vehicle & ~kept
        np.testing.assert_array_equal(s.points[other], clean.points[other])  # other beams bit-identical
    assert 0.1 < lost_far[0] < lost_far[2] and lost_far[2] > 0.5  # measured 0.20 and 0.72 (117 points)


def test_cross_sensor_keeps_the_subset(corpora):
    for k in SEVERITIES:
        s = sweep(corpora, ConditionRef("cross_sensor", k))
        kept = cross_sensor_channels(32, k)
        assert len(s.points) == kept * round(1084 * 0.5)  # every ray stored: channels x half the columns
        assert s.ring.max() < kept
