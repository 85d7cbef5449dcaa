"""Small inputs for tests, benchmarks and quick experiments: a reduced scene recipe written as YAML.

The full ``urban`` recipe (a 400 m square) takes seconds to compile; the small one keeps its roads, agents
and assets on a 140 m square with 70 m blocks, so a corpus of a frame or two is generated in seconds.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .scene.recipe import asset_path, load_recipe

__all__ = ["write_small_recipe"]


def write_small_recipe(folder: str | Path, base: str = "urban", name: str | None = None) -> Path:
    """Write ``<folder>/<name>.yaml``: recipe ``base`` on a 140 m square with 70 m blocks (asset paths made
    absolute, so the file works from any folder); returns its path. ``name`` defaults to ``<base>_small``."""
    recipe = load_recipe(base)
    data = recipe.model_dump(mode="json", exclude={"base_dir"})
    data.update(name=name or f"{base}_small", extent=[140.0, 140.0])
    data["roads"]["block"] = [70.0, 70.0]
    for i, asset in enumerate(data["assets"]):
        asset["file"] = str(asset_path(recipe, i).resolve())
    path = Path(folder) / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
