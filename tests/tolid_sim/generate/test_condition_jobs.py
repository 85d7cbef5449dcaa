"""Jobs under adverse conditions: one corpus per rig per condition group, named <rig>-<slug>, sharing the
rig's random stream and recording the conditions in the manifest header."""

from __future__ import annotations

import math

import pytest

from tolid_sim.conditions import ConditionRef, parse_condition
from tolid_sim.errors import UserError
from tolid_sim.generate import make_job, parse_condition_group
from tolid_sim.verify import vibration_std


def test_groups_name_corpora_and_share_streams():
    fog2, snow1 = ConditionRef("fog", 2), ConditionRef("snow", 1)
    job = make_job(["nuscenes", "semantickitti"], "urban", 1, 1, 0, conditions=[(), (fog2,), (fog2, snow1)])
    names = [r.name for r in job.rig_specs()]
    assert names == [
        "nuscenes", "nuscenes-fog-2", "nuscenes-fog-2-snow-1",
        "semantickitti", "semantickitti-fog-2", "semantickitti-fog-2-snow-1",
    ]  # fmt: skip
    assert [job.stream(i) for i in range(6)] == [0, 0, 0, 1, 1, 1]
    clean, fog = job.rig_specs()[:2]
    assert fog.lidars == clean.lidars and fog.cameras == clean.cameras
    header = job.header(fog)
    assert header["conditions"] == [fog2.record()]
    assert header["conditions"][0]["params"]["extinction_per_m"] == 0.03
    assert header["base_rig"] == "nuscenes"  # verify takes the base rig's range noise from it
    assert "conditions" not in job.header(clean)  # a clean corpus' manifest is what it was


def test_clean_job_is_unchanged():
    job = make_job(["nuscenes", "semantickitti"], "urban", 1, 1, 0)
    assert job.rig_streams is None and [job.stream(i) for i in range(2)] == [0, 1]
    assert "conditions" not in job.header(job.rig_specs()[0])


def test_rig_conditions_add_to_the_flag():
    job = make_job(["nuscenes"], "urban", 1, 1, 0, conditions=[(ConditionRef("beam_missing", 1),)])
    (rig,) = job.rig_specs()
    assert [str(r) for r in rig.condition_refs()] == ["beam_missing:1"]
    header = job.header(rig)
    dead = header["dead_channels"]["LIDAR_TOP"]
    assert len(dead) == 8 and dead == sorted(set(dead)) and all(0 <= c < 32 for c in dead)
    assert job.header(rig)["dead_channels"] == dead_again(rig)


def dead_again(rig):
    job = make_job(["nuscenes"], "urban", 1, 1, 0, conditions=[(ConditionRef("beam_missing", 1),)])
    return job.header(job.rig_specs()[0])["dead_channels"]


def test_parse_condition_group():
    assert parse_condition_group("clean") == ()
    assert parse_condition_group("fog:2") == (ConditionRef("fog", 2),)
    assert parse_condition_group("fog:2+wet_ground:3") == (
        ConditionRef("fog", 2),
        ConditionRef("wet_ground", 3),
    )
    for bad in ("fog:2+fog:3", "fog", "fog:4", "mist:1"):
        with pytest.raises(UserError):
            parse_condition_group(bad)


def test_same_condition_twice_in_a_rig_is_one_line():
    rig_job = make_job(["nuscenes"], "urban", 1, 1, 0, conditions=[(parse_condition("fog:1"),)])
    (rig,) = rig_job.rig_specs()
    with pytest.raises(UserError, match="fog:1 and fog:2 both given"):
        rig.with_conditions([parse_condition("fog:2")])


def test_vibration_std_from_the_manifest():
    ref = ConditionRef("motion_blur", 3)
    assert vibration_std({"conditions": [ref.record()]}) == pytest.approx(0.10 * math.sqrt(1.01))
    assert vibration_std({"conditions": [ConditionRef("fog", 1).record()]}) == 0.0
    assert vibration_std({}) == 0.0 and vibration_std([]) == 0.0


def test_gate_allows_the_motion_blur_displacement():
    """D = 0.3 m: the median limit grows by D, the class share by K_CLASS·D/Z_NEAR; the p99 is not judged
    unless given."""
    from tolid_sim.verify import K_CLASS, Z_NEAR_M, Thresholds

    clean = Thresholds().limits(0.02, 0.003, 10**6)
    blurred = Thresholds().limits(0.02, 0.003, 10**6, 0.3)
    assert blurred["median-depth"] - clean["median-depth"] == pytest.approx(0.3)
    assert blurred["p99-rel-depth"] is None  # a point moved across a depth edge takes any error
    assert Thresholds(max_p99_rel_depth_error=0.5).limits(0.02, 0.003, 10**6, 0.3)["p99-rel-depth"] == 0.5
    assert clean["class-agreement"] - blurred["class-agreement"] == pytest.approx(
        K_CLASS * 0.3 / Z_NEAR_M, rel=0.01
    )


def test_kept_ring_share_from_the_manifest():
    from tolid_sim.verify import kept_ring_share

    def share(*refs):
        return kept_ring_share({"conditions": [ConditionRef(*r).record() for r in refs]})

    assert share() == 1.0 and kept_ring_share({}) == 1.0
    assert share(("beam_missing", 3)) == pytest.approx(0.25)
    assert share(("cross_sensor", 2), ("beam_missing", 1)) == pytest.approx(0.5 * 0.75)
    assert share(("fog", 3)) == 1.0
