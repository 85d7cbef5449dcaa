"""Bad input gives one-line errors (UserError; the CLI prints `error: ...` and exits 2)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tolid.downstream import choose_split, downstream_config, load_backbone, open_labelled, parse_fraction
from tolid_sim.errors import UserError


def test_run_folder_without_checkpoint(tmp_path: Path):
    (tmp_path / "run").mkdir()
    with pytest.raises(UserError, match="no checkpoint"):
        load_backbone(tmp_path / "run")
    with pytest.raises(UserError, match="not a folder"):
        load_backbone(tmp_path / "missing")


def test_class_set_the_corpus_cannot_map(separable_corpus: Path):
    geometry = load_backbone(None, "tiny").geometry
    with pytest.raises(UserError, match="cannot be mapped to semantickitti19"):
        open_labelled(f"nuscenes:{separable_corpus}", geometry, "semantickitti19")


def test_split_without_labelled_points(noise_corpus: Path):
    root = noise_corpus
    geometry = load_backbone(None, "tiny").geometry
    with pytest.raises(UserError, match="no point carries a nuscenes16 class"):
        open_labelled(f"nuscenes:{root}", geometry)


def test_other_bad_input(tmp_path: Path):
    geometry = load_backbone(None, "tiny").geometry
    with pytest.raises(UserError, match="corpus folder not found"):
        open_labelled(f"nuscenes:{tmp_path / 'nope'}", geometry)
    with pytest.raises(UserError):
        downstream_config("tiny", ["epochz=3"])
    with pytest.raises(UserError):
        parse_fraction("150%")
    assert choose_split([f"t{i}" for i in range(200)], 1.0) == sorted(
        choose_split([f"t{i}" for i in range(200)], 1)
    )
    assert set(choose_split([f"t{i}" for i in range(200)], 1)) <= set(
        choose_split([f"t{i}" for i in range(200)], 10)
    )


def test_cli_prints_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    from tolid.cli import main

    (tmp_path / "run").mkdir()
    code = main(["probe", "--run", str(tmp_path / "run"), "--train", f"nuscenes:{tmp_path}", "--val",
                 f"nuscenes:{tmp_path}"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and "no checkpoint" in err[0]
