"""`tolid study` on a minimal setting writes a complete report.

The minimal study runs the real pipeline (simulator, pretraining, probes) at the smallest size: two rigs,
one train and one val scene of a small urban recipe, one frame each, cameras rendered at 1/10 resolution.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import pytest

from tolid.study.study import (
    STUDY_PRESETS,
    VAL_SEED_OFFSET,
    _generate_split,
    _scaled_rigs,
    condition_levels,
    run_study,
)
from tolid_sim.errors import UserError
from tolid_sim.testing import write_small_recipe


def test_minimal_study_writes_complete_report(tmp_path: Path):
    tiny = STUDY_PRESETS["tiny"]
    s = dataclasses.replace(
        tiny, rigs=("nuscenes", "semantickitti"), scene=str(write_small_recipe(tmp_path)), train_scenes=1,
        val_scenes=1, frames=1, workers=1, camera_scale=0.1,
        pretrain_overrides=(*tiny.pretrain_overrides, "max_steps=2"), probe_overrides=("epochs=2",),
        probe_seeds=2,
    )  # fmt: skip
    out = tmp_path / "study"
    result = run_study(s, out, "tolid study (test)")
    assert result.backbones == [
        "random-init",
        "pretrained (all, random teacher)",
        "pretrained (all, oracle teacher)",
    ]
    for name in result.backbones:
        m = result.matrix(name)
        assert m.shape == (2, 2) and ((m >= 0) & (m <= 1)).all()
        assert result.seed_matrices(name).shape == (2, 2, 2)
    report = (out / "report.md").read_text()
    for text in ("## Verdict", "## random-init", "## pretrained (all, oracle teacher)", "minus random-init",
                 "heatmap.png", "| **nuscenes** |", "| **semantickitti** |", "Command: `tolid study (test)`",
                 "Wall time", "- whole matrix: ", "- in-domain ", "- cross-sensor ", "2 probe seeds averaged",
                 "oracle (simulator labels)", "pretrained (all, oracle teacher) vs pretrained (all, random "
                 "teacher)", "95 % interval", "bootstrap over the 1 val scenes",
                 "## Transfer against sensor distance", "Spearman"):  # fmt: skip
        assert text in report, text
    assert (out / "transfer_vs_distance.png").stat().st_size > 1000
    assert (out / "heatmap.png").stat().st_size > 1000
    record = json.loads((out / "results.json").read_text())
    assert set(record["miou"]) == set(result.backbones) and "miou_per_probe_seed" in record
    assert set(record["miou_intervals"]) == set(result.backbones)
    assert record["teachers"]["pretrained (all, oracle teacher)"] == "oracle (simulator labels)"
    assert record["distances"]["chamfer_m"][0][1] > 0
    for split in ("train", "val"):
        for rig in s.rigs:
            assert json.loads((out / "corpora" / split / rig / "manifest.json").read_text())["complete"]
    assert (out / "rigs" / "nuscenes.yaml").is_file()  # the camera-scaled rig actually generated
    assert (out / "pretrain" / "oracle" / "all" / "checkpoints").is_dir()
    assert json.loads((out / "pretrain" / "oracle" / "all" / "run.json").read_text())["teacher"] == (
        "oracle (simulator labels)"
    )
    # every generated corpus passed `tolid-sim verify`, and the report says so with its figures
    assert sorted(record["verify"]) == [
        "train/nuscenes",
        "train/semantickitti",
        "val/nuscenes",
        "val/semantickitti",
    ]
    for name, v in record["verify"].items():
        assert v["counts"]["samples"] == 1 and v["counts"]["points"] > 1000, name
        assert f"| {name} | 1 |" in report, name
    # a rerun reuses the corpora and the finished pretraining, and gives the same matrices
    again = run_study(s, out, None)
    assert again.miou == result.miou
    assert again.info["generate"]["train"] == {"skipped": True}
    # a corpus damaged after generation stops the study, naming the corpus and the file
    cloud = next((out / "corpora" / "val" / "semantickitti" / "samples").rglob("*.pcd.bin"))
    cloud.write_bytes(cloud.read_bytes()[:-7])
    with pytest.raises(UserError, match=r"val/semantickitti fails verify .*pcd\.bin"):
        run_study(s, out, None)


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}  # fmt: skip


def test_minimal_study_under_two_conditions(tmp_path: Path):
    """The simulator's study with ``--condition fog:1 --condition snow:2``: the val split is also captured
    under each (verified), every probe is scored by Robo3D's CE and RR against random-init, and the clean
    val corpus is the one a study without conditions generates (every file byte for byte but the manifest,
    which lists the corpora generated alongside)."""
    tiny = STUDY_PRESETS["tiny"]
    s = dataclasses.replace(
        tiny, rigs=("nuscenes",), scene=str(write_small_recipe(tmp_path)), train_scenes=1, val_scenes=1,
        frames=2, workers=1, camera_scale=0.1, teachers=("random",), conditions=("fog:1", "snow:2"),
        pretrain_overrides=(*tiny.pretrain_overrides, "max_steps=2"), probe_overrides=("epochs=2",),
        probe_seeds=2,
    )  # fmt: skip
    out = tmp_path / "study"
    result = run_study(s, out, "tolid study (test)")
    record = json.loads((out / "results.json").read_text())
    assert sorted(record["verify"]) == [
        "train/nuscenes",
        "val/nuscenes",
        "val/nuscenes-fog-1",
        "val/nuscenes-snow-2",
    ]
    for name, cond in (("nuscenes-fog-1", "fog"), ("nuscenes-snow-2", "snow")):
        manifest = json.loads((out / "corpora" / "val" / name / "manifest.json").read_text())
        assert manifest["complete"] and [c["name"] for c in manifest["conditions"]] == [cond]
        assert record["verify"][f"val/{name}"]["counts"]["samples"] == 2
    assert not (out / "corpora" / "train" / "nuscenes-fog-1").exists()  # train stays clean
    rob = record["robustness"]
    row = "pretrained (all, random teacher)"
    assert rob["columns"] == ["clean", "fog-1", "snow-2"]
    assert rob["ce"]["random-init"] == {"nuscenes": {"fog": 1.0, "snow": 1.0}}
    assert rob["mce"]["random-init"] == {"nuscenes": 1.0}
    for name in ("random-init", row):
        m = rob["miou"][name]["nuscenes"]
        assert m["clean"] == result.miou[name]["nuscenes"]["nuscenes"]
        assert 0 < m["fog-1"] <= 1 and 0 < m["snow-2"] <= 1
        assert rob["rr"][name]["nuscenes"]["snow"] == pytest.approx(m["snow-2"] / m["clean"])
    report = (out / "report.md").read_text()
    assert "## Robustness under adverse conditions (Robo3D)" in report
    assert f"| {row} | " in report
    assert "| backbone | clean mIoU | fog CE | fog RR | snow CE | snow RR |" in report
    assert "The random-teacher row distils an untrained ViT" in report
    assert "| val/nuscenes-fog-1 | 2 |" in report
    # the clean val corpus is what the clean study generates; the conditioned sweeps are not the clean ones
    clean = dataclasses.replace(s, conditions=())
    _generate_split(_scaled_rigs(clean, tmp_path / "clean"), tmp_path / "clean" / "val", VAL_SEED_OFFSET, 1)
    a, b = _digests(tmp_path / "clean" / "val" / "nuscenes"), _digests(out / "corpora" / "val" / "nuscenes")
    assert set(a) == set(b) and len(a) > 10
    assert [k for k in a if a[k] != b[k]] == ["manifest.json"]
    # conditions added to a finished clean split: only the conditioned corpora are generated (the clean one
    # untouched), the same as those generated together with the clean one
    again = _generate_split(_scaled_rigs(s, tmp_path / "clean"), tmp_path / "clean" / "val", VAL_SEED_OFFSET,
                            1, ((), *((ref,) for ref in condition_levels(s))))  # fmt: skip
    assert "skipped" not in again and _digests(tmp_path / "clean" / "val" / "nuscenes") == a
    for name in ("nuscenes-fog-1", "nuscenes-snow-2"):
        c, d = _digests(tmp_path / "clean" / "val" / name), _digests(out / "corpora" / "val" / name)
        assert set(c) == set(d) and [k for k in c if c[k] != d[k]] == ["manifest.json"], name
    clean_sweeps = [a[k] for k in sorted(a) if k.startswith("samples/LIDAR_TOP/")]
    for name in ("nuscenes-fog-1", "nuscenes-snow-2"):  # file names hold the rig name: compare in order
        c = _digests(out / "corpora" / "val" / name)
        sweeps = [c[k] for k in sorted(c) if k.startswith("samples/LIDAR_TOP/")]
        assert len(sweeps) == len(clean_sweeps) == 2 and set(sweeps).isdisjoint(clean_sweeps), name
