"""Scene recipes: presets, digests and one-line errors naming the field or file."""

from __future__ import annotations

import copy

import pytest
import yaml

from tolid_sim.cli import main
from tolid_sim.errors import SpecError
from tolid_sim.presets import preset_names, resolve
from tolid_sim.scene.recipe import Recipe, load_recipe, load_recipe_dict


def _urban() -> dict:
    return copy.deepcopy(yaml.safe_load(resolve("scenes", "urban").read_text()))


@pytest.mark.parametrize("name", ["urban", "suburban", "highway"])
def test_presets_load(name):
    assert name in preset_names("scenes")
    rec = load_recipe(name)
    assert isinstance(rec, Recipe) and rec.name == name
    assert len(rec.digest()) == 64 and rec.digest() == load_recipe(name).digest()
    assert {"road", "lane_marking", "car", "vegetation", "trunk", "pole", "building"} <= set(
        rec.requested_classes()
    )


def test_digest_changes_with_content_not_location(tmp_path):
    data = _urban()
    path = tmp_path / "copy.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_recipe(path).digest() == load_recipe("urban").digest()
    data["road_users"]["car"]["moving_per_km"] = 9.5
    path.write_text(yaml.safe_dump(data))
    assert load_recipe(path).digest() != load_recipe("urban").digest()


@pytest.mark.parametrize(
    "mutate, field, words",
    [
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (lambda d: d["roads"].update(lanes=2), "roads.lanes", "unknown key"),
        (
            lambda d: d["road_users"]["car"].update(moving_per_km=-3),
            "road_users.car.moving_per_km",
            "greater than",
        ),
        (lambda d: d["vegetation"].update(tree_per_ha=-1), "vegetation.tree_per_ha", "greater than"),
        (lambda d: d["buildings"].update(frontage_fill=1.5), "buildings.frontage_fill", "less than"),
        (lambda d: d["ego"].update(speed=[12, 8]), "ego.speed", "reversed"),
        (lambda d: d["assets"][0].update({"class": "spaceship"}), "assets[0].class", "unknown class"),
        (
            lambda d: d["assets"][1]["class_patterns"][0].update({"class": "ufo"}),
            "class_patterns[0].class",
            "ufo",
        ),
        (
            lambda d: d["assets"].append({"file": "x.fbx", "class": "wall"}),
            "assets[2]",
            "unsupported asset type",
        ),
        (lambda d: d["assets"].append({"file": "x.obj"}), "assets[2]", "needs a class"),
        (lambda d: d["roads"].update(block=[200, 80]), "roads.block[0]", "fewer than two roads"),
        (lambda d: d["lighting"].update(sun_elevation_deg=[-5, 30]), "lighting", "(0, 90]"),
        (lambda d: d.update(extent=[100, -3]), "extent[1]", "greater than 0"),
    ],
)
def test_bad_recipes_name_the_field(tmp_path, mutate, field, words):
    data = _urban()
    mutate(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError) as err:
        load_recipe(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and field in msg and words in msg, msg


def test_not_a_mapping_and_bad_yaml(tmp_path):
    with pytest.raises(SpecError, match="expected a mapping"):
        load_recipe_dict([1, 2], "list.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(SpecError, match="YAML syntax error"):
        load_recipe(bad)
    with pytest.raises(SpecError, match="unknown scene recipe preset"):
        load_recipe("atlantis")


def test_cli_prints_one_line_without_traceback(tmp_path, capsys):
    data = _urban()
    data["road_users"]["bus"]["moving_per_km"] = -1
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["scene", "info", "--scene", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "road_users.bus.moving_per_km" in err and len(err.splitlines()) == 1
    data = _urban()
    data["assets"][0]["file"] = "assets/missing.obj"
    path.write_text(yaml.safe_dump(data))
    assert main(["scene", "export", "--scene", str(path), "--out", str(tmp_path / "x.xml")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        "assets[0].file" in err and "missing.obj" in err and "not found" in err and len(err.splitlines()) == 1
    )
