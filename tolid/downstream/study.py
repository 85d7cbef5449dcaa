"""The controlled cross-sensor study: same scenes, several rigs, pretraining vs random initialisation.

1. **Corpora** — :func:`tolid_sim.generate.generate` captures the same procedural scenes with every rig
   (nuScenes layout): ``STUDY/corpora/train/<rig>`` from ``train_scenes`` scenes (seed ``seed``) and
   ``STUDY/corpora/val/<rig>`` from ``val_scenes`` held-out scenes (seed ``seed + 1000``). Every frame is
   a keyframe (labels and, for pretraining, images).
2. **Pretraining** — once per pretraining mix (default: every rig's train corpus), ``tolid pretrain`` into
   ``STUDY/pretrain/<mix>`` (resumed if interrupted, skipped when finished).
3. **Probe matrix** — for the random-init backbone and every pretrained one, a linear probe trained on
   rig A's train corpus is evaluated on rig B's val corpus, for all A, B; every corpus is paired with the
   same fixed camera rig (nuScenes) as in the paper.
4. **Report** — ``STUDY/report.md`` (matrices, differences, the verdict), ``STUDY/heatmap.png``,
   ``STUDY/results.json``.

Everything is a function of the settings, so rerunning a finished study only rewrites the report.
"""

from __future__ import annotations

import json
import logging
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tolid.data.corpus import CorpusSpec
from tolid_sim.errors import UserError

from .backbone import Backbone, load_backbone
from .config import DownstreamConfig, downstream_config
from .data import DEFAULT_RIG, LabelledCorpus, open_labelled
from .deploy import make_head
from .engine import evaluate_cached, extract_features
from .probe import deployment, train_frozen_head
from .report import write_report

__all__ = ["StudySettings", "STUDY_PRESETS", "StudyResult", "run_study", "parse_mix"]

log = logging.getLogger("tolid.downstream")

VAL_SEED_OFFSET = 1000
"""Held-out validation scenes use seed ``seed + VAL_SEED_OFFSET`` (different procedural scenes)."""


@dataclass(frozen=True)
class StudySettings:
    """Sizes of a study.

    Attributes:
        rigs: rig presets or YAML paths, one corpus each.
        scene: scene recipe preset or YAML.
        train_scenes, val_scenes: scenes per split; frames: LiDAR frames per scene (all keyframes).
        seed: generation and training seed.
        mixes: pretraining mixes, each a tuple of rig names (default: one mix of every rig).
        pretrain: pretraining preset (``tiny``/``paper``) and its ``key=value`` overrides.
        probe: downstream preset and overrides of the linear probes.
        probe_seeds: linear probes per cell (seeds ``seed .. seed + K - 1``, paired across backbones);
            the report uses their spread as the noise level of the comparison.
        classes: class set of the probes.
        probe_rig: the fixed camera rig of the deployment model.
        workers: generator worker processes.
        frame_rate: generator frame rate (None: the LiDARs' rate); lower spreads frames over the scene.
        camera_scale: render the rigs' cameras at this fraction of their resolution (intrinsics scaled
            with it; None: full size). Images only feed the pretraining teacher (crops resized to the
            model input, 56 px in ``tiny``), so this saves rendering time without changing the LiDAR or
            any camera geometry; the scaled rig specs are written to ``STUDY/rigs/``.
    """

    rigs: tuple[str, ...] = ("nuscenes", "semantickitti", "pandasetgt")
    scene: str = "urban"
    train_scenes: int = 2
    val_scenes: int = 1
    frames: int = 3
    seed: int = 0
    mixes: tuple[tuple[str, ...], ...] = ()
    pretrain: str = "tiny"
    pretrain_overrides: tuple[str, ...] = ()
    probe: str = "tiny"
    probe_overrides: tuple[str, ...] = ()
    probe_seeds: int = 3
    classes: str = "nuscenes16"
    probe_rig: str = DEFAULT_RIG
    workers: int = 1
    frame_rate: float | None = 2.0
    camera_scale: float | None = None


STUDY_PRESETS: dict[str, StudySettings] = {
    "tiny": StudySettings(
        train_scenes=3,
        val_scenes=2,
        frames=4,
        pretrain="tiny",
        pretrain_overrides=(
            "epochs=16",
            "data.num_workers=0",
            "progress=false",
            "log_every=5",
            "checkpoint_every=1000",
            "keep_checkpoints=1",
            "threads=1",
        ),
        probe="tiny",
        probe_overrides=("epochs=40",),
        workers=2,
        camera_scale=0.25,
    ),
    "paper": StudySettings(
        train_scenes=40,
        val_scenes=10,
        frames=40,
        pretrain="paper",
        pretrain_overrides=("progress=false",),
        probe="paper",
        frame_rate=None,
    ),
}


@dataclass
class StudyResult:
    """Matrices ``miou[backbone][train rig][val rig]`` in [0, 1] (mean over probe seeds; ``runs`` holds the
    per-seed values), timings and paths."""

    out: Path
    rigs: list[str]
    backbones: list[str]
    miou: dict[str, dict[str, dict[str, float]]]
    runs: dict[str, dict[str, dict[str, list[float]]]] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def matrix(self, backbone: str) -> np.ndarray:
        """``(A, B)`` mean mIoU over the probe seeds."""
        return np.array([[self.miou[backbone][a][b] for b in self.rigs] for a in self.rigs])

    def seed_matrices(self, backbone: str) -> np.ndarray:
        """``(K, A, B)`` mIoU of each probe seed."""
        return np.array([[self.runs[backbone][a][b] for b in self.rigs] for a in self.rigs]).transpose(
            2, 0, 1
        )


def parse_mix(text: str, rigs: list[str]) -> tuple[str, ...]:
    """``"all"`` or ``"rigA+rigB"`` -> a tuple of rig names (checked against the study's rigs)."""
    if text == "all":
        return tuple(rigs)
    names = tuple(n for n in text.split("+") if n)
    bad = [n for n in names if n not in rigs]
    if not names or bad:
        raise UserError(f"--mix {text!r}: expected 'all' or rig names joined by '+' among {', '.join(rigs)}")
    return names


def _mix_name(mix: tuple[str, ...], rigs: list[str]) -> str:
    return "all" if list(mix) == rigs else "+".join(mix)


def _rig_names(rigs: tuple[str, ...]) -> list[str]:
    from tolid_sim.spec import load_rig

    names = [load_rig(r).name for r in rigs]
    if len(set(names)) != len(names):
        raise UserError(f"--rig: two rigs share a name ({', '.join(names)})")
    return names


def _scaled_rigs(s: StudySettings, out: Path) -> StudySettings:
    """``s`` with its rigs replaced by camera-scaled copies written to ``out/rigs`` (same rig names)."""
    if not s.camera_scale or s.camera_scale == 1.0:
        return s
    if not 0 < s.camera_scale <= 1:
        raise UserError(f"camera_scale {s.camera_scale}: expected a fraction in (0, 1]")
    from tolid_sim.camera import scale_rig
    from tolid_sim.spec import dump_rig, load_rig

    paths = []
    for r in s.rigs:
        rig = scale_rig(load_rig(r), s.camera_scale)
        path = out / "rigs" / f"{rig.name}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        dump_rig(rig, path)
        paths.append(str(path))
    return replace(s, rigs=tuple(paths))


def _generate_split(s: StudySettings, out: Path, seed: int, scenes: int) -> dict[str, Any]:
    from tolid_sim.generate import generate, make_job

    job = make_job(
        list(s.rigs), s.scene, scenes, s.frames, seed, "nuscenes", keyframe_every=1, frame_rate=s.frame_rate
    )
    done = all(_complete(out / r.name) for r in job.rig_specs())
    if done:
        return {"skipped": True}
    return generate(job, out, workers=s.workers, progress=sys.stderr.isatty())


def _verify_corpora(roots: dict[str, Path], rigs: list[str]) -> dict[str, dict]:
    """``tolid-sim verify`` of every generated corpus (integrity, then projection consistency over all
    cameras), logged; a corpus that fails stops the study before any training."""
    from tolid_sim.verify import verify_corpus

    out = {}
    for split, root in roots.items():
        for rig in rigs:
            report = verify_corpus(root / rig)
            log.info("%s", report.text())
            if not report.ok:
                raise UserError(
                    f"study: the generated corpus {root / rig} fails verify ({len(report.problems)} "
                    f"problem(s), first: {report.problems[0]}); delete that folder and rerun the study"
                )
            out[f"{split}/{rig}"] = {
                "counts": report.counts,
                "consistency": report.consistency.get("all cameras", {}),
            }
    return out


def _complete(root: Path) -> bool:
    try:
        return bool(json.loads((root / "manifest.json").read_text()).get("complete"))
    except (OSError, ValueError):
        return False


def _pretrain(s: StudySettings, corpora: list[Path], out: Path) -> Path:
    from tolid.train import checkpoint as ckpt
    from tolid.train.config import load_config, validate_config
    from tolid.train.pretrain import pretrain

    cfg = load_config(s.pretrain, [*s.pretrain_overrides, f"seed={s.seed}"])
    raw = cfg.model_dump(mode="json")
    raw["data"]["corpora"] = [CorpusSpec("nuscenes", str(c), name=c.name).to_dict() for c in corpora]
    cfg = validate_config(raw, "study")
    resume = ckpt.latest_checkpoint(out) is not None
    pretrain(cfg, out, resume=resume)
    return out


def _probe_matrix(
    backbone: Backbone,
    trains: dict[str, LabelledCorpus],
    vals: dict[str, LabelledCorpus],
    cfg: DownstreamConfig,
    seeds: int = 1,
) -> dict[str, dict[str, list[float]]]:
    """``miou[train rig][val rig]`` = one value per probe seed (``cfg.seed + k``); frozen features are
    extracted once (without augmentation) and shared by the seeds."""
    dev = cfg.torch_device()
    deploy = deployment(backbone, device=dev)
    val_cache = {b: extract_features(deploy, corpus) for b, corpus in vals.items()}
    out: dict[str, dict[str, list[float]]] = {}
    for a, train in trains.items():
        train_cache = None if cfg.augment else extract_features(deploy, train)
        out[a] = {b: [] for b in vals}
        for k in range(seeds):
            c = replace(cfg, seed=cfg.seed + k)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(c.seed)
                head = make_head("linear", deploy.out_channels, train.num_classes).to(dev)
            train_frozen_head(deploy, head, train, c, f"probe {a} seed {c.seed}", cache=train_cache)
            for b, cache in val_cache.items():
                cm = evaluate_cached(head, cache, train.num_classes, vals[b].label, train.class_set)
                out[a][b].append(cm.miou())
        means = ", ".join(f"{b} {100 * np.mean(v):.1f}" for b, v in out[a].items())
        log.info("probe %s [%s]: %s", a, backbone.source, means)
    return out


CorpusMaker = Callable[[StudySettings, Path, int, int], dict[str, Any]]
"""``(settings, split folder, seed, scenes) -> summary``: writes ``<split folder>/<rig name>`` for every rig
(nuScenes layout, labelled, with camera images); the default is the simulator (:mod:`tolid_sim.generate`)."""


def run_study(
    settings: StudySettings,
    out: str | Path,
    command: str | None = None,
    make_corpora: CorpusMaker | None = None,
) -> StudyResult:
    """Run (or resume) the study into ``out``; returns the matrices (the report is written too).

    ``make_corpora`` replaces the simulator (tests use small analytic corpora to stay within seconds)."""
    s = settings
    out = Path(out)
    if s.train_scenes < 1 or s.val_scenes < 1 or s.frames < 1:
        raise UserError("a study needs at least one train scene, one val scene and one frame")
    rigs = _rig_names(s.rigs)
    mixes = list(s.mixes) or [tuple(rigs)]
    for mix in mixes:
        parse_mix("+".join(mix), rigs)
    probe_cfg = downstream_config(s.probe, list(s.probe_overrides) + [f"seed={s.seed}"])
    if probe_cfg.threads:
        torch.set_num_threads(probe_cfg.threads)
    out.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    tic = time.perf_counter()
    train_root, val_root = out / "corpora" / "train", out / "corpora" / "val"
    log.info(
        "study: generating %d train + %d val scenes x %d frames for %s",
        s.train_scenes,
        s.val_scenes,
        s.frames,
        ", ".join(rigs),
    )
    make = make_corpora or _generate_split
    gen_s = _scaled_rigs(s, out) if make_corpora is None else s
    gen = {
        "train": make(gen_s, train_root, s.seed, s.train_scenes),
        "val": make(gen_s, val_root, s.seed + VAL_SEED_OFFSET, s.val_scenes),
    }
    seconds["generate"] = time.perf_counter() - tic
    verified: dict[str, dict] = {}
    if make_corpora is None:
        tic = time.perf_counter()
        verified = _verify_corpora({"train": train_root, "val": val_root}, rigs)
        seconds["verify"] = time.perf_counter() - tic
    pre_overrides = [*s.pretrain_overrides, f"seed={s.seed}"]
    backbones: dict[str, Backbone] = {"random-init": load_backbone(None, s.pretrain, overrides=pre_overrides)}
    tic = time.perf_counter()
    for mix in mixes:
        name = _mix_name(mix, rigs)
        log.info("study: pretraining on %s", name)
        run_dir = _pretrain(s, [train_root / r for r in mix], out / "pretrain" / name)
        backbones[f"pretrained ({name})"] = load_backbone(run_dir)
    seconds["pretrain"] = time.perf_counter() - tic
    tic = time.perf_counter()
    geometry = backbones["random-init"].geometry
    trains = {
        r: open_labelled(
            CorpusSpec("nuscenes", str(train_root / r), name=r),
            geometry,
            s.classes,
            s.probe_rig,
            what="train",
        )
        for r in rigs
    }
    vals = {
        r: open_labelled(
            CorpusSpec("nuscenes", str(val_root / r), name=r), geometry, s.classes, s.probe_rig, what="val"
        )
        for r in rigs
    }
    for name, b in backbones.items():
        if b.geometry != geometry:
            raise UserError(f"backbone {name}: its data geometry differs from the random-init one")
    runs = {name: _probe_matrix(b, trains, vals, probe_cfg, s.probe_seeds) for name, b in backbones.items()}
    miou = {
        n: {a: {b: float(np.mean(v)) for b, v in row.items()} for a, row in m.items()}
        for n, m in runs.items()
    }
    seconds["probe"] = time.perf_counter() - tic
    result = StudyResult(
        out,
        rigs,
        list(backbones),
        miou,
        runs,
        seconds,
        {
            "settings": asdict(s),
            "command": command,
            "generate": gen,
            "verify": verified,
            "train_samples": {r: len(c) for r, c in trains.items()},
            "val_samples": {r: len(c) for r, c in vals.items()},
            "backbones": {n: b.source for n, b in backbones.items()},
            "probe_config": probe_cfg.to_dict(),
        },
    )
    write_report(result)
    return result


def command_line() -> str:
    return " ".join(shlex.quote(a) for a in ["tolid", *sys.argv[1:]])
