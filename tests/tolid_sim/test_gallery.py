"""``tolid-sim gallery``: one sheet of every condition at every severity (the clean capture first)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from tolid_sim.cli import main
from tolid_sim.cli_testing import expect_clean_error, run_cli
from tolid_sim.conditions import CONDITIONS
from tolid_sim.gallery import CELL_W
from tolid_sim.spec import dump_rig
from tolid_sim.testing import tiny_rig, write_small_recipe


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("gallery")
    rig = d / "nuscenes.yaml"
    dump_rig(tiny_rig("nuscenes", cameras=1, camera_scale=0.1), rig)
    return str(rig), str(write_small_recipe(d))


def test_sheet_holds_every_condition_and_severity(inputs, tmp_path):
    """One run of the command: the clean row (one cell) and a row per condition of three cells, each a
    camera image beside a bird's-eye view; one line per capture with its points and cost."""
    rig, recipe = inputs
    out = tmp_path / "sheet.png"
    argv = ["gallery", "--rig", rig, "--scene", recipe, "--seed", "2", "--out", str(out), "--max-kb", "50000"]
    res = run_cli(main, argv)
    assert res.status == 0, res.stderr
    sheet = np.asarray(Image.open(out).convert("RGB"))
    assert sheet.shape[1] == 3 * 2 * CELL_W and sheet.shape[0] % (1 + len(CONDITIONS)) == 0
    rows = np.split(sheet, 1 + len(CONDITIONS))
    assert not rows[0][:, 2 * CELL_W :].any()  # the clean row has one cell
    assert all(r[:, : 2 * CELL_W].any() and r[:, 4 * CELL_W :].any() for r in rows[1:])
    points = {}
    for line in res.stdout.splitlines()[1:]:
        label, n = line.split()[:2]
        points[label] = int(n)
    assert list(points)[0] == "clean" and len(points) == 1 + 3 * len(CONDITIONS)
    assert points["cross_sensor:3"] < points["cross_sensor:1"] < points["clean"]
    assert points["beam_missing:3"] < points["beam_missing:1"] < points["clean"]


def test_bad_gallery_inputs(inputs, tmp_path):
    rig, recipe = inputs
    base = ["gallery", "--rig", rig, "--scene", recipe]
    expect_clean_error(main, [*base, "--out", str(tmp_path / "x.jpg")], "--out")
    expect_clean_error(main, [*base, "--out", str(tmp_path / "x.png"), "--camera", "CAM_NOPE"], "--camera")
    expect_clean_error(main, [*base, "--out", str(tmp_path / "x.png"), "--max-kb", "10"], "--max-kb")
    expect_clean_error(
        main, ["gallery", "--rig", "no_such_rig", "--out", str(tmp_path / "x.png")], "no_such_rig"
    )
    assert not list(tmp_path.iterdir())
