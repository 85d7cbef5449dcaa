"""``tolid-sim merge``: join shards of one generation run into a single corpus per rig.

Tokens, file names and table rows are pure functions of the run's seed, scene and frame, so a merge is
the union of the shards' files and frame fragments followed by one table assembly: the result equals
the corpus an unsharded run writes.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

from .errors import UserError
from .generate import MANIFEST, corpus_writer, finalize_corpus

_VARIABLE = ("shard", "complete", "frames")


def _rig_corpora(folder: Path) -> list[Path]:
    if (folder / MANIFEST).exists():
        return [folder]
    found = sorted(p.parent for p in folder.glob(f"*/{MANIFEST}"))
    if not found:
        raise UserError(f"{folder}: no tolid-sim corpus here (no {MANIFEST} in it or its subfolders)")
    return found


def copy_corpus(src: Path, dst: Path) -> None:
    """Hard-link (or copy) every file of ``src`` into ``dst`` (used by merge)."""
    for p in src.rglob("*"):
        if p.is_file() and p.name != MANIFEST:
            target = dst / p.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            if target.exists():
                continue
            try:
                os.link(p, target)
            except OSError:
                shutil.copy2(p, target)


def merge(sources: list[Path], out: Path) -> dict[str, dict]:
    """Merge shard folders (run folders with rig subfolders, or rig corpora) into ``out/<rig>/``."""
    groups: dict[str, list[tuple[Path, dict]]] = {}
    for src in sources:
        if not src.is_dir():
            raise UserError(f"{src}: folder not found")
        for corpus in _rig_corpora(src):
            try:
                manifest = json.loads((corpus / MANIFEST).read_text())
            except json.JSONDecodeError:
                raise UserError(f"{corpus / MANIFEST}: corrupt manifest") from None
            groups.setdefault(manifest["rig"], []).append((corpus, manifest))
    results = {}
    for rig, parts in sorted(groups.items()):
        header = {k: v for k, v in parts[0][1].items() if k not in _VARIABLE}
        for corpus, manifest in parts[1:]:
            other = {k: v for k, v in manifest.items() if k not in _VARIABLE}
            diff = sorted(k for k in header.keys() | other.keys() if header.get(k) != other.get(k))
            if diff:
                raise UserError(
                    f"{corpus} is not a shard of the same run as {parts[0][0]} ({', '.join(diff)} differ)"
                )
        shards = [m.get("shard") for _, m in parts]
        if len(set(shards)) != len(shards):
            raise UserError(f"rig {rig}: the same shard is given twice ({shards})")
        dst = out / rig
        if (dst / MANIFEST).exists():
            existing = {
                k: v for k, v in json.loads((dst / MANIFEST).read_text()).items() if k not in _VARIABLE
            }
            if existing != header:
                raise UserError(f"{dst} holds a different corpus; refusing to merge into it")
        elif dst.exists() and any(dst.iterdir()):
            raise UserError(f"{dst} exists and is not a tolid-sim corpus; refusing to write into it")
        for corpus, _ in parts:
            copy_corpus(corpus, dst)
        writer = corpus_writer(header["format"], dst, rig, header["corpus_key"], header["recipe"])
        expected = header["scenes"] * header["frames_per_scene"]
        results[rig] = finalize_corpus(writer, dst, header, None, expected)
    return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sources", nargs="+", type=Path, help="shard output folders")
    parser.add_argument("--out", type=Path, required=True)


def run(args: argparse.Namespace) -> int:
    results = merge(args.sources, args.out)
    for rig in results:
        manifest = json.loads((args.out / rig / MANIFEST).read_text())
        state = "complete" if manifest["complete"] else "INCOMPLETE (some shards missing)"
        print(f"{rig}: {len(manifest['frames'])} frames, {state} -> {args.out / rig}")
    return 0
