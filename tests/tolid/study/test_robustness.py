"""Robo3D's robustness metrics (CE, RR, mCE, mRR) by hand, and a study evaluating its probes under two
conditions on small analytic corpora."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tolid.cli import main
from tolid.study import study as study_mod
from tolid.study.robustness import corruption_error, resilience_rate, robo3d_scores, robustness_study
from tolid.study.study import RANDOM_INIT, STUDY_PRESETS, StudySettings, rig_names, run_study
from tolid_sim.cli_testing import expect_clean_error
from tolid_sim.errors import UserError
from tolid_sim.formats.capture import FrameCapture, LidarCapture
from tolid_sim.formats.nuscenes import NuScenesWriter
from tolid_sim.geometry import make_transform, yaw_matrix
from tolid_sim.spec import dump_rig, load_rig

ROAD, BUILDING = 11, 18  # sim class ids: driveable_surface, manmade


def test_ce_and_rr_by_hand() -> None:
    # fog at three severities, snow at one; CE_i = sum(1 - m) / sum(1 - base), RR_i = sum(m) / (L * clean)
    model = {"fog": [0.6, 0.5, 0.3], "snow": [0.45]}
    base = {"fog": [0.5, 0.4, 0.2], "snow": [0.3]}
    s = robo3d_scores(model, 0.8, base)
    assert s.ce["fog"] == pytest.approx(1.6 / 1.9)  # (0.4 + 0.5 + 0.7) / (0.5 + 0.6 + 0.8)
    assert s.ce["snow"] == pytest.approx(0.55 / 0.7)
    assert s.rr["fog"] == pytest.approx(1.4 / 2.4)  # (0.6 + 0.5 + 0.3) / (3 * 0.8)
    assert s.rr["snow"] == pytest.approx(0.45 / 0.8)
    assert s.mce == pytest.approx((1.6 / 1.9 + 0.55 / 0.7) / 2)
    assert s.mrr == pytest.approx((1.4 / 2.4 + 0.45 / 0.8) / 2)
    # the baseline against itself: CE exactly 1 by definition
    own = robo3d_scores(base, 0.7, base)
    assert own.ce == {"fog": 1.0, "snow": 1.0} and own.mce == 1.0
    # no error to compare with, no clean mIoU: NaN, never a division by zero
    assert np.isnan(corruption_error([0.9, 0.8], [1.0, 1.0]))
    assert np.isnan(resilience_rate([0.5], 0.0))
    # vectorised over leading axes (bootstrap draws, probe seeds)
    ce = corruption_error([[0.5, 0.5], [0.0, 0.0]], [[0.5, 0.5], [0.5, 0.5]])
    assert ce.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match="differ"):
        corruption_error([0.5, 0.5], [0.5])


def test_matches_robo3d_published_table() -> None:
    """nuScenes-C of Robo3D's README (per-corruption mIoU averaged over the three severities): MinkUNet-34
    against the MinkUNet-18 baseline gives mCE 96.37 %, mRR 75.08 % (clean 76.90); MinkUNet-18 100 % and
    74.44 % (clean 75.76). CE of the averaged mIoUs equals CE of the sums when both use three severities."""
    names = ["fog", "wet_ground", "snow", "motion_blur", "beam_missing", "crosstalk", "incomplete_echo", "cs"]
    m18 = [53.64, 73.91, 40.35, 73.39, 68.54, 26.58, 63.83, 50.95]
    m34 = [56.91, 74.93, 37.50, 75.24, 70.10, 29.32, 64.96, 52.96]
    base = {n: [v / 100] for n, v in zip(names, m18, strict=True)}
    s = robo3d_scores({n: [v / 100] for n, v in zip(names, m34, strict=True)}, 0.7690, base)
    assert 100 * s.mce == pytest.approx(96.37, abs=0.01) and 100 * s.mrr == pytest.approx(75.08, abs=0.01)
    s = robo3d_scores(base, 0.7576, base)
    assert s.mce == 1.0 and 100 * s.mrr == pytest.approx(74.44, abs=0.01)


def _cm(tp0: int, tp1: int, miss0: int = 0, miss1: int = 0) -> np.ndarray:
    """2-class confusion matrix: ``miss0`` class-0 points predicted 1, ``miss1`` class-1 predicted 0."""
    return np.array([[tp0, miss0], [miss1, tp1]], dtype=np.int64)


def test_robustness_study_by_hand() -> None:
    """One rig, two val scenes, one seed: a model perfect on clean data that misreads 10 class-1 points per
    scene under fog:1, a baseline that misreads 10 on clean data and 30 under fog:1; hand IoUs from the
    summed matrices; the baseline's CE is 1 in every draw."""
    clean_m = np.stack([_cm(10, 10), _cm(10, 10)])  # IoU 1
    # summed [[20, 0], [20, 20]]: IoU0 = 20 / (20 + 40 - 20), IoU1 = 20 / (40 + 20 - 20): mIoU 0.5
    fog_m = np.stack([_cm(10, 10, 0, 10), _cm(10, 10, 0, 10)])
    clean_b = fog_m.copy()  # mIoU 0.5
    # summed [[20, 0], [60, 20]]: IoU0 = 20 / (20 + 80 - 20), IoU1 = 20 / (80 + 20 - 20): mIoU 0.25
    fog_b = np.stack([_cm(10, 10, 0, 30), _cm(10, 10, 0, 30)])
    shape = (1, 1, 1)  # P, K, A
    rob = robustness_study(
        {"base": clean_b.reshape(*shape, 2, 2, 2), "model": clean_m.reshape(*shape, 2, 2, 2)},
        {"base": fog_b.reshape(*shape, 1, 2, 2, 2), "model": fog_m.reshape(*shape, 1, 2, 2, 2)},
        ["fog-1"], {"fog": [1]}, ["r"], "base", draws=200,
    )  # fmt: skip
    assert rob.miou["model"][0].tolist() == [1.0, 0.5] and rob.miou["base"][0].tolist() == [0.5, 0.25]
    sc = rob.scores("model")
    assert sc["ce"][0, 0] == pytest.approx(0.5 / 0.75) and sc["rr"][0, 0] == pytest.approx(0.5)
    assert sc["mce"][0] == sc["ce"][0, 0] and sc["mrr"][0] == sc["rr"][0, 0]  # one condition
    assert rob.scores("base")["rr"][0, 0] == pytest.approx(0.25 / 0.5)
    assert (rob.scores("base", "draws")["ce"] == 1.0).all()  # exactly, in every bootstrap draw
    # both scenes are alike: every draw gives the point estimate
    assert np.allclose(rob.scores("model", "draws")["ce"], 0.5 / 0.75)
    rec = rob.to_dict()
    assert rec["ce"]["base"] == {"r": {"fog": 1.0}} and rec["mce_intervals"]["base"] == {"r": [1.0, 1.0]}
    assert rec["miou"]["model"]["r"] == {"clean": 1.0, "fog-1": 0.5}
    assert rec["rr_per_probe_seed"]["model"]["r"]["fog"] == [0.5]


# ------------------------------------------------------------------------------------------------
# A study on analytic corpora


def _frames(seed: int, scene: int, frames: int, rig_index: int, severity: float) -> list[FrameCapture]:
    """LiDAR-only keyframes of one scene: a ground ring (z = -1.8 m, dark, road) and a wall ring (z in
    [0, 3] m, bright, building) that intensity and height separate; each rig samples its own points
    (rig_index). Under a condition a share ``severity`` of the wall points looks like ground (height and
    intensity of the road, label unchanged), drawn from its own generator: the clean draws stay."""
    out = []
    for f in range(frames):
        rng = np.random.default_rng([seed, scene, f, rig_index])
        n = 300 + 100 * rig_index
        az = rng.uniform(-np.pi, np.pi, n)
        ground = np.arange(n) % 2 == 0
        r = np.where(ground, rng.uniform(3, 7, n), rng.uniform(6, 7.5, n))
        z = np.where(ground, -1.8 + rng.normal(0, 0.02, n), rng.uniform(0.0, 3.0, n))
        intensity = np.where(ground, 10.0, 200.0) + rng.normal(0, 2, n)
        if severity:
            fake = ~ground & (np.random.default_rng([seed, scene, f, rig_index, 99]).random(n) < severity)
            z = np.where(fake, -1.8, z)
            intensity = np.where(fake, 10.0, intensity)
        lidar = LidarCapture(
            channel="LIDAR_TOP", points=np.stack([r * np.cos(az), r * np.sin(az), z], 1).astype(np.float32),
            intensity=intensity.astype(np.float32), ring=rng.integers(0, 32, n).astype(np.uint16),
            time=np.sort(rng.uniform(0, 0.05, n)), instance=np.zeros(n, np.int32),
            sim_class=np.where(ground, ROAD, BUILDING).astype(np.int16), timestamp=100.0 * scene + 0.5 * f,
            T_world_from_ego=make_transform(yaw_matrix(0.0), [2.0 * f, 0.0, 0.0]),
            T_ego_from_sensor=make_transform(yaw_matrix(0.0), [0.9, 0.0, 1.8]),
        )  # fmt: skip
        out.append(FrameCapture(scene, f"sep-{scene:04d}", f, True, [lidar], [], []))
    return out


SEVERITY_SHARE = {"fog": 0.15, "snow": 0.25}
"""Share of the wall points that look like ground per severity step, per condition (test values)."""


def analytic_corpora(
    s: StudySettings, root: Path, seed: int, scenes: int, conditions: tuple[tuple[Any, ...], ...]
) -> dict[str, Any]:
    """The study's corpus maker for tests: ``root/<rig>`` per clean capture, ``root/<rig>-<slug>`` per
    conditioned one, all of the same scenes."""
    written = []
    for i, rig in enumerate(rig_names(s.rigs)):
        for refs in conditions:
            share = sum(SEVERITY_SHARE[r.name] * r.severity for r in refs)
            name = rig + "".join(f"-{r.slug}" for r in refs)
            writer = NuScenesWriter(root / name, name, "test", "test-city")
            for scene in range(scenes):
                for frame in _frames(seed, scene, s.frames, i, share):
                    writer.write_frame(frame)
            writer.finalize()
            written.append(name)
    return {"corpora": written}


def _settings(**changes: Any) -> StudySettings:
    sizes: dict[str, Any] = dict(
        rigs=("nuscenes", "semantickitti"), train_scenes=1, val_scenes=2, frames=2, teachers=(),
        probe_overrides=("epochs=8", "lr=0.05", "batch_size=1"), probe_seeds=2, bootstrap_draws=200,
    )  # fmt: skip
    return dataclasses.replace(STUDY_PRESETS["tiny"], **{**sizes, **changes})


@pytest.fixture
def two_backbones(monkeypatch: pytest.MonkeyPatch) -> str:
    """Random-init plus a second, differently seeded random initialisation as the study's other row (the
    analytic corpora have no camera images to pretrain on); returns its name."""
    other = "random-init (seed 7)"
    real = study_mod._backbones

    def backbones(s, rigs, mixes, train_root, out):
        rows = real(s, rigs, mixes, train_root, out)
        rows[other] = [study_mod.load_backbone(None, s.pretrain, overrides=[*s.pretrain_overrides, "seed=7"])]
        return rows

    monkeypatch.setattr(study_mod, "_backbones", backbones)
    return other


def test_study_with_two_conditions(tmp_path: Path, two_backbones: str) -> None:
    s = _settings(conditions=("fog:1,2", "snow:2"))
    result = run_study(s, tmp_path / "study", "tolid study (test)", make_corpora=analytic_corpora)
    record = json.loads((tmp_path / "study" / "results.json").read_text())
    rob = record["robustness"]
    rigs = ["nuscenes", "semantickitti"]
    assert rob["baseline"] == RANDOM_INIT and rob["conditions"] == {"fog": [1, 2], "snow": [2]}
    assert rob["columns"] == ["clean", "fog-1", "fog-2", "snow-2"] and rob["val_scenes"] == 2
    for key in ("miou", "ce", "rr", "mce", "mrr"):
        for suffix in ("", "_intervals", "_per_probe_seed"):
            assert set(rob[key + suffix]) == {RANDOM_INIT, two_backbones}, key + suffix
    base = rob["ce"][RANDOM_INIT]
    assert base == {r: {"fog": 1.0, "snow": 1.0} for r in rigs}  # exactly 100 %, by definition
    assert rob["mce"][RANDOM_INIT] == {r: 1.0 for r in rigs}
    assert rob["mce_intervals"][RANDOM_INIT] == {r: [1.0, 1.0] for r in rigs}
    assert rob["ce_per_probe_seed"][RANDOM_INIT]["nuscenes"]["fog"] == [1.0, 1.0]
    for name in (RANDOM_INIT, two_backbones):
        for r in rigs:
            m = rob["miou"][name][r]
            # the clean column is the in-domain cell of the cross-sensor matrix
            assert m["clean"] == pytest.approx(result.miou[name][r][r])
            # ground-looking wall points are misread: mIoU falls with the severity
            assert m["clean"] > m["fog-1"] > m["fog-2"], (name, r, m)
            assert m["clean"] > m["snow-2"], (name, r, m)
            # RR and CE from the stored mIoUs, by the definitions
            b = rob["miou"][RANDOM_INIT][r]
            fog_rr = (m["fog-1"] + m["fog-2"]) / (2 * m["clean"])
            assert rob["rr"][name][r]["fog"] == pytest.approx(fog_rr)
            fog_ce = (2 - m["fog-1"] - m["fog-2"]) / (2 - b["fog-1"] - b["fog-2"])
            assert rob["ce"][name][r]["fog"] == pytest.approx(fog_ce)
            assert rob["mrr"][name][r] == pytest.approx((fog_rr + m["snow-2"] / m["clean"]) / 2)
            lo, hi = rob["mrr_intervals"][name][r]
            assert lo <= hi and len(rob["mrr_per_probe_seed"][name][r]) == 2
    assert rob["ce"][two_backbones]["nuscenes"]["fog"] != 1.0
    assert record["settings"]["conditions"] == ["fog:1,2", "snow:2"]
    assert record["condition_val_samples"]["semantickitti-snow-2"] == 4  # 2 scenes x 2 frames
    report = (tmp_path / "study" / "report.md").read_text()
    for text in ("## Robustness under adverse conditions (Robo3D)", "### nuscenes", "### semantickitti",
                 "| backbone | clean mIoU | fog CE | fog RR | snow CE | snow RR | mCE | mRR |",
                 "| random-init | ", f"| {two_backbones} | ", "100.0 [100.0, 100.0]", "fog 1, 2; snow 2",
                 "not comparable with Robo3D's tables", "fewer severities for fog, snow",
                 "| backbone | clean | fog-1 | fog-2 | snow-2 |"):  # fmt: skip
        assert text in report, text
    # the conditions change nothing of the clean study: the same matrices without them
    clean = run_study(_settings(), tmp_path / "clean", None, make_corpora=analytic_corpora)
    assert clean.miou == result.miou and clean.runs == result.runs and clean.robustness is None
    clean_record = json.loads((tmp_path / "clean" / "results.json").read_text())
    assert "robustness" not in clean_record and "condition_val_samples" not in clean_record
    assert "Robustness" not in (tmp_path / "clean" / "report.md").read_text()


@pytest.mark.parametrize(
    ("condition", "needles"),
    [
        ("fog:4", ("--condition", "severity 4 of fog", "1 (light)")),
        ("haze:1", ("--condition", "unknown condition 'haze'", "fog")),
        ("fog", ("--condition 'fog'", "NAME:SEVERITIES")),
        ("fog:1,1", ("--condition 'fog:1,1'", "listed twice")),
    ],
)
def test_bad_condition_is_one_line(tmp_path: Path, condition: str, needles: tuple[str, ...]) -> None:
    expect_clean_error(main, ["study", "--out", str(tmp_path / "s"), "--condition", condition], *needles)
    assert not (tmp_path / "s").exists()


def test_condition_given_twice_and_not_applicable(tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"--condition 'fog:2': fog:2 is already given"):
        run_study(_settings(conditions=("fog:1,2", "fog:2")), tmp_path / "s", make_corpora=analytic_corpora)
    # cross_sensor:3 keeps a quarter of the channels: 3 of a 12-channel LiDAR, fewer than the 4 it keeps
    rig = load_rig("nuscenes")
    beams = rig.lidar.beams.model_copy(update={
        "elevation_deg": rig.lidar.beams.elevation_deg[:12], "azimuth_offset_deg": None,
        "time_offset_us": None, "origin_offset_m": None})  # fmt: skip
    small = rig.lidar.model_copy(update={"beams": beams})
    dump_rig(rig.model_copy(update={"name": "twelve", "lidars": [small]}), tmp_path / "twelve.yaml")
    with pytest.raises(UserError, match=r"^--condition cross_sensor:3 on rig twelve: .*12 channels.*keep 3"):
        run_study(
            _settings(rigs=(str(tmp_path / "twelve.yaml"),), conditions=("fog:1", "cross_sensor:3")),
            tmp_path / "s", make_corpora=analytic_corpora,
        )  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_cli_passes_conditions_and_disk_estimate_counts_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[StudySettings] = []

    def fake_run_study(s: StudySettings, out: Path, command: str | None = None) -> Any:
        seen.append(s)
        raise UserError("stop here")

    monkeypatch.setattr(study_mod, "run_study", fake_run_study)
    argv = ["study", "--out", str(tmp_path / "s"), "--condition", "fog:1,2,3", "--condition", "snow:2"]
    expect_clean_error(main, argv, "stop here")
    assert seen[0].conditions == ("fog:1,2,3", "snow:2")
    # the val split is captured once clean and once per condition-severity: 4 more val splits
    s = _settings(train_scenes=3, val_scenes=2)
    clean = study_mod.study_disk_bytes(s)
    per_scene = (clean - 200 * 2**20) / (3 + 2)  # 200 MiB for the runs
    with_conditions = dataclasses.replace(s, conditions=("fog:1,2,3", "snow:2"))
    assert study_mod.study_disk_bytes(with_conditions) - clean == pytest.approx(4 * 2 * per_scene)
