"""`tolid study` on a minimal setting writes a complete report.

The corpora come from the analytic synthetic writer (:func:`tolid.data.synthetic.write_synthetic_corpus`,
the real nuScenes writer, same scenes for both rigs) instead of the simulator: one simulated frame of the
three rigs takes about a minute on two CPU cores (full-size camera renders), which alone would exceed this
test's time budget. The simulator path is the same code from ``make_corpora`` on.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from tolid.data.synthetic import write_synthetic_corpus
from tolid.downstream.study import STUDY_PRESETS, StudySettings, run_study

BEAMS = {"nuscenes": 16, "semantickitti": 32}  # two "sensors" of different vertical resolution


def synthetic_maker(s: StudySettings, split: Path, seed: int, scenes: int) -> dict:
    for rig in s.rigs:
        write_synthetic_corpus(split / rig, scenes=scenes, frames=s.frames, cameras=2, image_scale=0.05,
                               beams=BEAMS[rig], columns=120, max_range=30.0, seed=seed)  # fmt: skip
    return {"synthetic": True}


def test_minimal_study_writes_complete_report(tmp_path: Path):
    s = dataclasses.replace(
        STUDY_PRESETS["tiny"], rigs=("nuscenes", "semantickitti"), train_scenes=1, val_scenes=1, frames=2,
        pretrain_overrides=STUDY_PRESETS["tiny"].pretrain_overrides + ("max_steps=2",),
        probe_overrides=("epochs=2",),
    )  # fmt: skip
    result = run_study(s, tmp_path / "study", "tolid study (test)", make_corpora=synthetic_maker)
    out = tmp_path / "study"
    assert result.backbones == ["random-init", "pretrained (all)"]
    for name in result.backbones:
        m = result.matrix(name)
        assert m.shape == (2, 2) and ((m >= 0) & (m <= 1)).all()
    report = (out / "report.md").read_text()
    for text in ("## Verdict", "## random-init", "## pretrained (all)", "minus random-init", "heatmap.png",
                 "| **nuscenes** |", "Command: `tolid study (test)`", "Wall time"):  # fmt: skip
        assert text in report, text
    assert any(v in report for v in ("Pretraining helped", "Pretraining hurt", "No clear effect"))
    for text in ("- whole matrix: ", "- in-domain ", "- cross-sensor ", "3 paired probe seeds"):
        assert text in report, text
    assert (out / "heatmap.png").stat().st_size > 1000
    record = json.loads((out / "results.json").read_text())
    assert set(record["miou"]) == set(result.backbones)
    assert (out / "pretrain" / "all" / "checkpoints").is_dir()
    # a rerun resumes: corpora and pretraining are reused, the matrices are the same
    again = run_study(s, out, None, make_corpora=lambda *a: {"skipped": True})
    assert again.miou == result.miou
