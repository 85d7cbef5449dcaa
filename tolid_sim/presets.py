"""Preset lookup: ``sensors/<name>.yaml`` and ``scenes/<name>.yaml`` by name, from a checkout or a wheel.

In a checkout the folders sit at the repository root; an installed wheel carries them as the data
packages ``tolid_sim._sensors`` and ``tolid_sim._scenes`` (see setup.py).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .errors import SpecError

KINDS = {"sensors": "rig", "scenes": "scene recipe"}


def preset_dir(kind: str) -> Path:
    """Folder holding the presets of ``kind`` ('sensors' or 'scenes')."""
    if kind not in KINDS:
        raise ValueError(f"unknown preset kind {kind!r}")
    checkout = Path(__file__).resolve().parent.parent / kind
    if checkout.is_dir():
        return checkout
    return Path(str(resources.files(f"tolid_sim._{kind}")))


def preset_names(kind: str) -> list[str]:
    """Sorted preset names of ``kind``."""
    return sorted(p.stem for p in preset_dir(kind).glob("*.yaml"))


def resolve(kind: str, name_or_path: str | Path) -> Path:
    """Path of a preset name or an existing YAML path; :class:`SpecError` listing presets otherwise."""
    text = str(name_or_path)
    path = Path(text)
    if path.suffix in (".yaml", ".yml") or path.exists() or "/" in text:
        if not path.exists():
            raise SpecError(f"{path}: file not found")
        return path
    candidate = preset_dir(kind) / f"{text}.yaml"
    if candidate.exists():
        return candidate
    names = ", ".join(preset_names(kind))
    raise SpecError(
        f"unknown {KINDS[kind]} preset {text!r}; available: {names} (or give a path to a YAML file)"
    )
