"""Fixtures of the scene tests: small recipes derived from the presets, built once per session."""

from __future__ import annotations

import copy

import pytest

from tolid_sim.errors import load_yaml_file
from tolid_sim.presets import resolve
from tolid_sim.scene.recipe import load_recipe_dict


def small_recipe(preset: str = "urban", **overrides):
    """The preset with a small extent (fast builds) and ``overrides`` merged in (one level deep)."""
    path = resolve("scenes", preset)
    data = copy.deepcopy(load_yaml_file(path))
    if data["roads"]["layout"] == "grid":
        block = data["roads"]["block"]
        data["extent"] = [2 * block[0] + 10, 2 * block[1] + 10]
    else:
        data["extent"] = [420, 260]
        data["roads"]["corner_radius"] = 70
    data["terrain"]["margin"] = 20
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return load_recipe_dict(data, f"{path} (small)", path.resolve().parent)


@pytest.fixture(scope="session")
def small_urban():
    from tolid_sim.scene.builder import build_scene

    return build_scene(small_recipe("urban"), seed=5)
