"""The controlled cross-sensor study: same scenes, several rigs, pretraining vs random initialisation.

1. **Corpora** — :func:`tolid_sim.generate.generate` captures the same procedural scenes with every rig
   (nuScenes layout): ``STUDY/corpora/train/<rig>`` from ``train_scenes`` scenes (seed ``seed``) and
   ``STUDY/corpora/val/<rig>`` from ``val_scenes`` held-out scenes (seed ``seed + 1000``). Every frame is
   a keyframe (labels and, for pretraining, images).
2. **Pretraining** — per teacher (``random``: a seeded random ViT; ``oracle``: simulator labels,
   :mod:`tolid.models.oracle`; ``dinov2`` when checkpoints are given), pretraining mix (default: every
   rig's train corpus) and pretraining seed, ``tolid pretrain`` into ``STUDY/pretrain/<teacher>/<mix>``
   (``.../seed<k>`` with several seeds; resumed if interrupted, skipped when finished).
3. **Probe matrix** — for the random-init backbone and every pretrained one, a linear probe trained on
   rig A's train corpus is evaluated on rig B's val corpus, for all A, B; every corpus is paired with the
   same fixed camera rig (nuScenes) as in the paper. One confusion matrix is kept per val scene.
4. **Uncertainty** — a paired scene-level bootstrap over the val scenes (and pretraining seeds),
   :mod:`tolid.study.bootstrap`, gives a 95 % interval for every cell and every difference.
5. **Sensor distance** — the rigs' LiDARs compared on the same val scenes
   (:mod:`tolid.study.sensor_distance`), and each cell's transfer drop plotted against it.
6. **Robustness** (with ``--condition``) — the val split is also captured under each adverse condition
   and severity (``STUDY/corpora/val/<rig>-<condition>-<severity>``: the same scenes, trajectories and
   clean random draws; train stays clean); every probe trained on rig A's clean train split is also
   evaluated on rig A's conditioned val splits, and Robo3D's corruption error and resilience rate (CE, RR,
   mCE, mRR) against the random-init backbone follow (:mod:`tolid.study.robustness`).
7. **Report** — ``STUDY/report.md`` (matrices with intervals, differences, the verdict),
   ``STUDY/heatmap.png``, ``STUDY/transfer_vs_distance.png``, ``STUDY/results.json``.

Everything is a function of the settings, so rerunning a finished study only rewrites the report.
"""

from __future__ import annotations

import json
import logging
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tolid.data.corpus import CorpusSpec
from tolid.downstream.backbone import Backbone, load_backbone
from tolid.downstream.config import DownstreamConfig, downstream_config
from tolid.downstream.data import DEFAULT_RIG, LabelledCorpus, open_labelled
from tolid.downstream.deploy import make_head
from tolid.downstream.engine import confusion_per_sample, extract_features
from tolid.downstream.probe import deployment, train_frozen_head
from tolid.metrics import miou_of
from tolid_sim.errors import UserError, listing

from .bootstrap import SceneBootstrap, bootstrap_study
from .report import write_report
from .results import StudyResult
from .robustness import Robustness, robustness_study
from .sensor_distance import RigDistances, rig_distances

__all__ = [
    "StudySettings",
    "STUDY_PRESETS",
    "StudyResult",
    "run_study",
    "parse_mix",
    "rig_names",
    "backbone_name",
    "check_disk_space",
    "study_disk_bytes",
    "TEACHER_ROWS",
    "RANDOM_INIT",
    "condition_levels",
]

log = logging.getLogger("tolid.downstream")  # the logger `tolid.downstream.cli_common.setup_logging` shows

VAL_SEED_OFFSET = 1000
"""Held-out validation scenes use seed ``seed + VAL_SEED_OFFSET`` (different procedural scenes)."""
MAX_PRETRAIN_SEEDS = 100
"""Most pretrainings per row (``--pretrain-seeds``)."""
STUDY_FILES = frozenset(
    {"corpora", "pretrain", "rigs", "report.md", "heatmap.png", "transfer_vs_distance.png", "results.json"}
)
"""What a study writes into its folder; a non-empty ``--out`` holding anything else is refused."""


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
        teachers: the pretrained rows, by teacher (``random``, ``oracle``); ``dinov2`` is added when
            ``teacher_checkpoint`` is given (with ``student_checkpoint``, the paper's method).
        pretrain_seeds: pretrainings per (teacher, mix), seeds ``seed .. seed + P - 1`` (the random-init
            baseline uses the same seeds for its initialisation); the bootstrap resamples them.
        bootstrap_draws: draws of the scene-level bootstrap.
        distance_frames: paired val frames per rig pair for the sensor distance (None: all).
        conditions: adverse conditions the val split is also captured under, each ``NAME:SEVERITIES``
            (``"fog:1,2,3"``, ``"snow:2"``; :mod:`tolid_sim.conditions`), for the robustness scores.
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
    teachers: tuple[str, ...] = ("random", "oracle")
    teacher_checkpoint: str | None = None
    student_checkpoint: str | None = None
    pretrain_seeds: int = 1
    bootstrap_draws: int = 2000
    distance_frames: int | None = 16
    conditions: tuple[str, ...] = ()

    def teacher_rows(self) -> tuple[str, ...]:
        """The teachers of the pretrained rows, ``dinov2`` last when its checkpoint is given."""
        rows = tuple(t for t in self.teachers if t != "dinov2")
        return (*rows, "dinov2") if self.teacher_checkpoint else rows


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
    "small": StudySettings(
        train_scenes=8,
        val_scenes=12,
        frames=4,
        pretrain="tiny",
        pretrain_overrides=(
            "epochs=12",
            "data.num_workers=0",
            "progress=false",
            "log_every=10",
            "checkpoint_every=1000",
            "keep_checkpoints=1",
            "threads=1",
        ),
        probe="tiny",
        probe_overrides=("epochs=30",),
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


def rig_names(rigs: tuple[str, ...]) -> list[str]:
    """The rig names of ``rigs`` (presets or YAML paths), in order; :class:`UserError` naming the
    ``--rig`` that does not load, or when two rigs share a name (their corpora would share a folder)."""
    from tolid_sim.spec import load_rig

    names = []
    for r in rigs:
        try:
            names.append(load_rig(r).name)
        except UserError as err:
            raise UserError(f"--rig {r}: {err}") from None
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


Conditions = tuple[tuple[Any, ...], ...]
"""The captures of a split, each a tuple of :class:`tolid_sim.conditions.ConditionRef` (``()``: clean)."""
CLEAN_ONLY: Conditions = ((),)


def condition_levels(s: StudySettings) -> list[Any]:
    """The study's conditions (:class:`tolid_sim.conditions.ConditionRef`), grouped by condition in the
    order first given, severities in the order given; one-line UserError naming ``--condition`` for a bad
    entry or a severity given twice."""
    from tolid_sim.conditions import ConditionRef, parse_condition_levels

    levels: dict[str, list[int]] = {}
    for text in s.conditions:
        for ref in parse_condition_levels(text, "--condition"):
            if ref.severity in levels.get(ref.name, []):
                raise UserError(
                    f"--condition {text!r}: {ref} is already given by another --condition; list each "
                    "severity once"
                )
            levels.setdefault(ref.name, []).append(ref.severity)
    return [ConditionRef(name, sev) for name, sevs in levels.items() for sev in sevs]


def _check_conditions_apply(s: StudySettings, refs: list[Any]) -> None:
    """One-line UserError naming ``--condition`` when a condition cannot apply to one of the rigs."""
    from tolid_sim.spec import load_rig

    for r in s.rigs:
        rig = load_rig(r)
        for ref in refs:
            try:
                rig.with_conditions([ref])
            except UserError as err:
                raise UserError(f"--condition {ref} on rig {rig.name}: {err}") from None


def _conditioned_names(rigs: list[str], refs: list[Any]) -> dict[str, list[str]]:
    """``{rig: ["<rig>-<condition>-<severity>", ...]}``: the folders of each rig's conditioned val corpora
    (:meth:`tolid_sim.spec.RigSpec.with_conditions` names them so), in the order of ``refs``."""
    return {r: [f"{r}-{ref.slug}" for ref in refs] for r in rigs}


def _generate_split(
    s: StudySettings, out: Path, seed: int, scenes: int, conditions: Conditions = CLEAN_ONLY
) -> dict[str, Any]:
    """Generate a split into ``out``: one job for the captures of ``conditions`` that are not complete yet
    (a capture is complete when every rig's corpus under it is), so conditions added to a finished study
    are generated without touching its clean corpora. Either way every corpus of a rig shares the rig's
    random stream (:func:`tolid_sim.generate.make_job`): the same scenes, trajectories and clean draws."""
    from tolid_sim.generate import generate, make_job
    from tolid_sim.spec import load_rig

    bases = [load_rig(r) for r in s.rigs]
    missing = tuple(
        c for c in conditions if not all(_complete(out / b.with_conditions(list(c)).name) for b in bases)
    )
    if not missing:
        return {"skipped": True}
    extra = {} if missing == CLEAN_ONLY else {"conditions": missing}
    job = make_job(
        list(s.rigs), s.scene, scenes, s.frames, seed, "nuscenes", keyframe_every=1, frame_rate=s.frame_rate,
        **extra,
    )  # fmt: skip
    return generate(job, out, workers=s.workers, progress=sys.stderr.isatty())


def _verify_corpora(roots: dict[str, tuple[Path, list[str]]]) -> dict[str, dict]:
    """``tolid-sim verify`` of every generated corpus (``{split: (folder, corpus names)}``; integrity, then
    projection consistency over all cameras), logged; a corpus that fails stops the study before any
    training."""
    from tolid_sim.verify import verify_corpus

    out = {}
    for split, (root, names) in roots.items():
        for rig in names:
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


TEACHER_ROWS = {"random": "random teacher", "oracle": "oracle teacher", "dinov2": "DINOv2 teacher"}
"""Row label of each teacher kind (:mod:`tolid.train.teachers`)."""
RANDOM_INIT = "random-init"


def backbone_name(mix: str, teacher: str) -> str:
    """Report name of a pretrained row, e.g. ``pretrained (all, oracle teacher)``."""
    return f"pretrained ({mix}, {TEACHER_ROWS[teacher]})"


def _pretrain(s: StudySettings, corpora: list[Path], out: Path, teacher: str, seed: int) -> Path:
    from tolid.train import checkpoint as ckpt
    from tolid.train.config import load_config, validate_config
    from tolid.train.pretrain import pretrain

    cfg = load_config(s.pretrain, [*s.pretrain_overrides, f"seed={seed}"])
    raw = cfg.model_dump(mode="json")
    raw["data"]["corpora"] = [CorpusSpec("nuscenes", str(c), name=c.name).to_dict() for c in corpora]
    cfg = validate_config(raw, "study")
    resume = ckpt.latest_checkpoint(out) is not None
    if teacher == "dinov2":
        pretrain(cfg, out, resume=resume, teacher=s.teacher_checkpoint, student=s.student_checkpoint)
    else:
        pretrain(cfg, out, resume=resume, teacher=teacher)
    return out


def _probe_matrix(
    backbone: Backbone,
    trains: dict[str, LabelledCorpus],
    vals: dict[str, LabelledCorpus],
    val_scene_index: dict[str, np.ndarray],
    n_scenes: int,
    cfg: DownstreamConfig,
    seeds: int = 1,
    conditioned: dict[str, list[tuple[LabelledCorpus, np.ndarray]]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(K, A, B, S, C, C)`` confusion matrices per probe seed (``cfg.seed + k``), train rig, val rig and
    val scene (``val_scene_index[b]``: the scene row of each val sample), and ``(K, A, L, S, C, C)`` of the
    probe of rig a on each of the ``L`` conditioned val corpora of rig a (``conditioned[a]``: corpus and
    scene rows; ``L = 0`` without conditions); frozen features are extracted once (without augmentation)
    and shared by the seeds."""
    dev = cfg.torch_device()
    deploy = deployment(backbone, device=dev)
    val_cache = {b: extract_features(deploy, corpus) for b, corpus in vals.items()}
    rigs = list(trains)
    conditioned = conditioned or {a: [] for a in rigs}
    cond_cache = {a: [(extract_features(deploy, c), rows) for c, rows in conditioned[a]] for a in rigs}
    C = next(iter(trains.values())).num_classes
    out = np.zeros((seeds, len(rigs), len(vals), n_scenes, C, C), dtype=np.int64)
    levels = len(conditioned[rigs[0]])
    cond_out = np.zeros((seeds, len(rigs), levels, n_scenes, C, C), dtype=np.int64)
    for i, (a, train) in enumerate(trains.items()):
        train_cache = None if cfg.augment else extract_features(deploy, train)
        for k in range(seeds):
            c = cfg.replace(seed=cfg.seed + k)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(c.seed)
                head = make_head("linear", deploy.out_channels, train.num_classes).to(dev)
            train_frozen_head(deploy, head, train, c, f"probe {a} seed {c.seed}", cache=train_cache)
            for j, (b, cache) in enumerate(val_cache.items()):
                per_sample = confusion_per_sample(head, cache, C)
                np.add.at(out[k, i, j], val_scene_index[b], per_sample)
                if per_sample.sum() == 0:
                    raise UserError(f"{vals[b].label}: the evaluation split has no labelled point")
            for m, (cache, rows) in enumerate(cond_cache[a]):
                np.add.at(cond_out[k, i, m], rows, confusion_per_sample(head, cache, C))
        means = ", ".join(
            f"{b} {100 * miou_of(out[:, i, j].sum(axis=1)).mean():.1f}" for j, b in enumerate(vals)
        )
        log.info("probe %s [%s]: %s", a, backbone.source, means)
        if levels:
            cond_means = ", ".join(f"{c.label} {100 * miou_of(cond_out[:, i, m].sum(axis=1)).mean():.1f}"
                                   for m, (c, _) in enumerate(conditioned[a]))  # fmt: skip
            log.info("probe %s [%s] under conditions: %s", a, backbone.source, cond_means)
    return out, cond_out


def _val_scenes(vals: dict[str, LabelledCorpus]) -> tuple[list[str], dict[str, np.ndarray]]:
    """The val scenes (shared by every rig: they captured the same scenes) and each sample's scene row."""
    per_rig = {r: c.scenes() for r, c in vals.items()}
    names = sorted({n for v in per_rig.values() for n in v})
    for r, v in per_rig.items():
        if sorted(set(v)) != names:
            raise UserError(f"val corpus {vals[r].label}: its scenes differ from the other rigs' val scenes")
    row = {n: i for i, n in enumerate(names)}
    return names, {r: np.array([row[n] for n in v], dtype=np.int64) for r, v in per_rig.items()}


def _scene_rows(corpus: LabelledCorpus, scenes: list[str]) -> np.ndarray:
    """The scene row (in the clean val split's ``scenes``) of each sample of a conditioned val corpus;
    UserError when it did not capture exactly the clean split's scenes."""
    own = corpus.scenes()
    if sorted(set(own)) != scenes:
        raise UserError(f"val corpus {corpus.label}: its scenes differ from the clean val split's scenes")
    row = {n: i for i, n in enumerate(scenes)}
    return np.array([row[n] for n in own], dtype=np.int64)


CorpusMaker = Callable[[StudySettings, Path, int, int, Conditions], dict[str, Any]]
"""``(settings, split folder, seed, scenes, conditions) -> summary``: writes ``<split folder>/<rig name>``
for every rig and capture of ``conditions`` (``()``: clean, ``<rig name>``; ``(fog:1,)``:
``<rig name>-fog-1``, the same scenes under the condition), nuScenes layout, labelled, with camera images;
the default is the simulator (:mod:`tolid_sim.generate`)."""


def check_study_folder(out: Path) -> None:
    """Refuse an ``--out`` that is a file, or a non-empty folder holding anything but a study's own
    folders and reports (:data:`STUDY_FILES`), before anything is written."""
    if out.exists() and not out.is_dir():
        raise UserError(f"study --out {out}: is a file; name a study folder")
    if not out.is_dir():
        return
    foreign = sorted(p.name for p in out.iterdir() if p.name not in STUDY_FILES)
    if foreign:
        raise UserError(
            f"study --out {out}: the folder is not empty and is not a study ({listing(foreign)}); nothing "
            "was changed; choose another --out (a new or empty folder, or a study to resume)"
        )


def _check_settings(s: StudySettings) -> None:
    """Every setting checked before anything is generated (one line each): sizes, seeds, teachers,
    checkpoints, the scene recipe and the pretraining and probe overrides."""
    from tolid_sim.argtypes import MAX_SEED

    if s.train_scenes < 1 or s.val_scenes < 1 or s.frames < 1:
        raise UserError("a study needs at least one train scene, one val scene and one frame")
    if s.pretrain_seeds < 1 or s.probe_seeds < 1:
        raise UserError("--pretrain-seeds and probe seeds must be at least 1")
    condition_levels(s)
    if not 0 <= s.seed <= MAX_SEED - VAL_SEED_OFFSET - max(s.pretrain_seeds, s.probe_seeds):
        raise UserError(
            f"--seed {s.seed}: expected a whole number in [0, {MAX_SEED - VAL_SEED_OFFSET - 100}]"
        )
    if s.workers < 1:
        raise UserError(f"--workers {s.workers}: expected at least 1 worker process")
    if s.bootstrap_draws < 100:
        raise UserError(f"bootstrap_draws {s.bootstrap_draws}: use at least 100 draws (default 2000)")
    bad = [t for t in s.teachers if t not in TEACHER_ROWS]
    if bad:
        raise UserError(f"--teacher {bad[0]!r}: expected one of {', '.join(TEACHER_ROWS)}")
    if "dinov2" in s.teachers and not s.teacher_checkpoint:
        raise UserError("study teacher dinov2 needs --teacher-checkpoint PATH.pth (DINOv2 weights)")
    if s.student_checkpoint and not s.teacher_checkpoint:
        raise UserError("--student-checkpoint without --teacher-checkpoint: give both DINOv2 checkpoints")
    for flag, path in (
        ("--teacher-checkpoint", s.teacher_checkpoint),
        ("--student-checkpoint", s.student_checkpoint),
    ):
        if path:
            from tolid.train.teachers import check_checkpoint_file

            check_checkpoint_file(path, flag)
    from tolid.train.config import load_config
    from tolid_sim.scene.recipe import load_recipe

    try:
        load_recipe(s.scene)
    except UserError as err:
        raise UserError(f"--scene {s.scene}: {err}") from None
    try:
        load_config(s.pretrain, [*s.pretrain_overrides, f"seed={s.seed}"])
    except UserError as err:
        raise UserError(f"--pretrain-set: {err}") from None
    try:
        downstream_config(s.probe, list(s.probe_overrides))
    except UserError as err:
        raise UserError(f"--probe-set: {err}") from None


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
    check_study_folder(out)
    _check_settings(s)
    rigs = rig_names(s.rigs)
    refs = condition_levels(s)
    _check_conditions_apply(s, refs)
    cond_names = _conditioned_names(rigs, refs)
    mixes = list(s.mixes) or [tuple(rigs)]
    for mix in mixes:
        parse_mix("+".join(mix), rigs)
    probe_cfg = downstream_config(s.probe, list(s.probe_overrides) + [f"seed={s.seed}"])
    if make_corpora is None:
        check_disk_space(s, out)
    if probe_cfg.threads:
        torch.set_num_threads(probe_cfg.threads)
    out.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    tic = time.perf_counter()
    train_root, val_root = out / "corpora" / "train", out / "corpora" / "val"
    log.info("study: generating %d train + %d val scenes x %d frames for %s", s.train_scenes,
             s.val_scenes, s.frames, ", ".join(rigs))  # fmt: skip
    make = make_corpora or _generate_split
    gen_s = _scaled_rigs(s, out) if make_corpora is None else s
    val_captures = CLEAN_ONLY + tuple((ref,) for ref in refs)
    gen = {
        "train": make(gen_s, train_root, s.seed, s.train_scenes, CLEAN_ONLY),
        "val": make(gen_s, val_root, s.seed + VAL_SEED_OFFSET, s.val_scenes, val_captures),
    }
    seconds["generate"] = time.perf_counter() - tic
    verified: dict[str, dict] = {}
    if make_corpora is None:
        tic = time.perf_counter()
        val_names = rigs + [n for r in rigs for n in cond_names[r]]
        verified = _verify_corpora({"train": (train_root, rigs), "val": (val_root, val_names)})
        seconds["verify"] = time.perf_counter() - tic
    tic = time.perf_counter()
    backbones = _backbones(s, rigs, mixes, train_root, out)
    seconds["pretrain"] = time.perf_counter() - tic
    tic = time.perf_counter()
    geometry = backbones[RANDOM_INIT][0].geometry
    for name, group in backbones.items():
        if any(b.geometry != geometry for b in group):
            raise UserError(f"backbone {name}: its data geometry differs from the random-init one")

    def corpus(root: Path, rig: str, what: str) -> LabelledCorpus:
        spec = CorpusSpec("nuscenes", str(root / rig), name=rig)
        return open_labelled(spec, geometry, s.classes, s.probe_rig, what=what)

    trains = {r: corpus(train_root, r, "train") for r in rigs}
    vals = {r: corpus(val_root, r, "val") for r in rigs}
    scenes, scene_index = _val_scenes(vals)
    conditioned = {}
    for r in rigs:
        conditioned[r] = []
        for name in cond_names[r]:
            c = corpus(val_root, name, "val")
            conditioned[r].append((c, _scene_rows(c, scenes)))
    probed = {
        name: [_probe_matrix(b, trains, vals, scene_index, len(scenes), probe_cfg, s.probe_seeds, conditioned)
               for b in group]
        for name, group in backbones.items()
    }  # fmt: skip
    scene_cms = {name: np.stack([p[0] for p in ps]) for name, ps in probed.items()}
    seconds["probe"] = time.perf_counter() - tic
    tic = time.perf_counter()
    boot = bootstrap_study(scene_cms, scenes, s.bootstrap_draws, s.seed)
    distances = None
    if len(rigs) > 1:
        distances = rig_distances({r: val_root / r for r in rigs}, max_frames=s.distance_frames)
    robust = None
    if refs:
        robust = _robustness(scene_cms, {n: np.stack([p[1] for p in ps]) for n, ps in probed.items()}, refs,
                             rigs, s)  # fmt: skip
    seconds["analysis"] = time.perf_counter() - tic
    result = _result(s, out, rigs, backbones, scene_cms, boot, distances, seconds)
    result.robustness = robust
    result.info.update(command=command, generate=gen, verify=verified, probe_config=probe_cfg.to_dict(),
                       train_samples={r: len(c) for r, c in trains.items()},
                       val_samples={r: len(c) for r, c in vals.items()})  # fmt: skip
    if refs:
        result.info["condition_val_samples"] = {
            n: len(c) for r in rigs for n, (c, _) in zip(cond_names[r], conditioned[r], strict=True)
        }
    write_report(result)
    return result


def _robustness(
    scene_cms: dict[str, np.ndarray],
    cond_cms: dict[str, np.ndarray],
    refs: list[Any],
    rigs: list[str],
    s: StudySettings,
) -> Robustness:
    """Robo3D's scores of every backbone against random-init from the in-domain clean confusion matrices
    (the diagonal of ``scene_cms``) and the conditioned ones ``(P, K, A, L, S, C, C)``."""
    eye = np.arange(len(rigs))
    clean = {n: cms[:, :, eye, eye] for n, cms in scene_cms.items()}  # (P, K, A, S, C, C)
    levels: dict[str, list[int]] = {}
    for ref in refs:
        levels.setdefault(ref.name, []).append(ref.severity)
    return robustness_study(clean, cond_cms, [ref.slug for ref in refs], levels, rigs, RANDOM_INIT,
                            s.bootstrap_draws, s.seed)  # fmt: skip


def _backbones(
    s: StudySettings, rigs: list[str], mixes: list[tuple[str, ...]], train_root: Path, out: Path
) -> dict[str, list[Backbone]]:
    """The random-init baseline and every pretrained row, one backbone per pretraining seed."""
    seeds = [s.seed + p for p in range(s.pretrain_seeds)]
    base = [load_backbone(None, s.pretrain, overrides=[*s.pretrain_overrides, f"seed={x}"]) for x in seeds]
    rows: dict[str, list[Backbone]] = {RANDOM_INIT: base}
    for teacher in s.teacher_rows():
        for mix in mixes:
            mix_name = _mix_name(mix, rigs)
            group = []
            for seed in seeds:
                folder = out / "pretrain" / teacher / mix_name
                if s.pretrain_seeds > 1:
                    folder = folder / f"seed{seed}"
                log.info("study: pretraining on %s, %s, seed %d", mix_name, TEACHER_ROWS[teacher], seed)
                run_dir = _pretrain(s, [train_root / r for r in mix], folder, teacher, seed)
                group.append(load_backbone(run_dir))
            rows[backbone_name(mix_name, teacher)] = group
    return rows


def _result(
    s: StudySettings,
    out: Path,
    rigs: list[str],
    backbones: dict[str, list[Backbone]],
    scene_cms: dict[str, np.ndarray],
    boot: SceneBootstrap,
    distances: RigDistances | None,
    seconds: dict[str, float],
) -> StudyResult:
    """Point estimates, per-probe-seed matrices (averaged over pretraining seeds) and provenance."""
    miou, runs = {}, {}
    for name, cms in scene_cms.items():
        per_seed = miou_of(cms.sum(axis=4)).mean(axis=0)  # (K, A, B)
        miou[name] = {a: {b: float(boot.point[name][i, j]) for j, b in enumerate(rigs)}
                      for i, a in enumerate(rigs)}  # fmt: skip
        runs[name] = {a: {b: [float(v) for v in per_seed[:, i, j]] for j, b in enumerate(rigs)}
                      for i, a in enumerate(rigs)}  # fmt: skip
    teachers = {RANDOM_INIT: "none (random initialisation)"}
    for name, group in backbones.items():
        if name != RANDOM_INIT:
            teachers[name] = _teacher_of(group[0])
    info = {
        "settings": asdict(s),
        "backbones": {n: [b.source for b in g] for n, g in backbones.items()},
        "teachers": teachers,
        "val_scenes": boot.scenes,
    }
    return StudyResult(out, rigs, list(backbones), miou, runs, seconds, info, boot, distances)


def _teacher_of(b: Backbone) -> str:
    """The teacher a pretrained backbone was distilled from, as its run named it."""
    from tolid.train.teachers import teacher_label

    mcfg = replace(b.model.cfg, teacher_checkpoint=b.config.get("model", {}).get("teacher_checkpoint"))
    return teacher_label(b.config.get("teacher_kind", "random"), mcfg)


BYTES_PER_RAY = 48
"""Stored bytes per LiDAR ray of a keyframe (points, sim arrays, labels), an upper estimate."""
BYTES_PER_PIXEL = 4
"""Stored bytes per camera pixel of a keyframe (JPEG, depth, class and instance PNGs), an upper estimate."""


def study_disk_bytes(s: StudySettings) -> int:
    """Upper estimate of the bytes a study's corpora take (every frame a keyframe; the val split once per
    condition too), plus 200 MB of runs."""
    from tolid_sim.spec import load_rig

    scale = s.camera_scale or 1.0
    per_frame = 0
    for r in s.rigs:
        rig = load_rig(r)
        per_frame += BYTES_PER_RAY * sum(lidar.rays_per_sweep for lidar in rig.lidars)
        per_frame += int(BYTES_PER_PIXEL * scale**2 * sum(c.size[0] * c.size[1] for c in rig.cameras))
    val_captures = 1 + len(condition_levels(s))  # the val split once clean and once per condition
    return per_frame * s.frames * (s.train_scenes + val_captures * s.val_scenes) + 200 * 2**20


def check_disk_space(s: StudySettings, out: Path) -> None:
    """One-line UserError when the disk of ``out`` has less free space than the study needs."""
    import shutil

    probe = out
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    need = study_disk_bytes(s)
    done = (out / "corpora").is_dir()
    if free < need and not done:
        raise UserError(
            f"study --out {out}: needs about {need / 2**30:.1f} GiB of free disk, {free / 2**30:.1f} GiB "
            "are free there; free some space or choose --out on another disk (or fewer --train-scenes, "
            "--val-scenes, --frames)"
        )


def command_line() -> str:
    return " ".join(shlex.quote(a) for a in ["tolid", *sys.argv[1:]])
