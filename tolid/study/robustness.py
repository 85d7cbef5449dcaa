"""Robustness of a study's probes under adverse conditions, as Robo3D measures it.

Robo3D (Kong et al., "Robo3D: Towards Robust and Reliable 3D Perception against Corruptions", ICCV 2023;
github ldkong1205/Robo3D ``docs/GET_STARTED.md``, "Evaluation Metrics") scores a model A under corruption
``i`` at severities ``l`` against a baseline model and against A's own clean mIoU:

- corruption error ``CE_i = sum_l (1 - mIoU_{i,l}) / sum_l (1 - mIoU^base_{i,l})`` (lower is better; the
  baseline has CE 1, i.e. 100 %, by definition), ``mCE = mean_i CE_i``;
- resilience rate ``RR_i = sum_l mIoU_{i,l} / (L * mIoU_clean)`` (higher is better), ``mRR = mean_i RR_i``.

Robo3D always evaluates ``L = 3`` severities (light, moderate, heavy) of ``N = 8`` corruptions. Here a
study names its own conditions and severities (``--condition fog:1,2,3 --condition snow:2``): ``L`` is
the number of severities evaluated for condition ``i``, the model and the baseline are always evaluated on
the same ones, so ``CE_i`` is the ratio of the mean errors over those severities and ``RR_i`` the mean
mIoU over them relative to clean; ``mCE`` and ``mRR`` average over the ``N`` conditions of the study. With
fewer than three severities, or other conditions than Robo3D's eight, the figures are not comparable with
Robo3D's published tables (a heavy severity alone weighs more than the mean of three).

In a study (:func:`robustness_study`) the baseline is the random-init backbone under the same probe
protocol, and each probe trained on rig ``a``'s clean train split is evaluated on rig ``a``'s val split
captured under each condition and severity (the same val scenes and trajectories as the clean split).
Every mIoU is the study's cell estimate: the mean over pretraining and probe seeds of the mIoU of the
confusion matrix summed over the val scenes. Uncertainty: a paired scene-level bootstrap as in
:mod:`tolid.study.bootstrap` (the same scene draw for the clean and every conditioned split, every backbone
and the baseline; pretraining seeds resampled when there are several), and the scores of each probe seed
(probe seeds are paired across backbones).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tolid.metrics import miou_of

from .bootstrap import _nan_means, interval

__all__ = [
    "CLEAN",
    "RobustnessScores",
    "Robustness",
    "corruption_error",
    "resilience_rate",
    "robo3d_scores",
    "robustness_study",
]

CLEAN = "clean"
"""Column name of the clean (unconditioned) val split."""


def corruption_error(miou: Any, base_miou: Any) -> np.ndarray:
    """``(...)`` CE of ``(..., L)`` mIoUs in [0, 1] of a model at ``L`` severities against the baseline's
    ``(..., L)`` at the same severities: ``sum (1 - miou) / sum (1 - base)``; NaN where the baseline has no
    error (mIoU 1 at every severity) or an mIoU is NaN."""
    m, b = np.asarray(miou, dtype=np.float64), np.asarray(base_miou, dtype=np.float64)
    if m.shape != b.shape or m.ndim < 1 or m.shape[-1] < 1:
        raise ValueError(f"corruption_error: mIoU shapes {m.shape} and {b.shape} differ or have no severity")
    num, den = (1.0 - m).sum(axis=-1), (1.0 - b).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def resilience_rate(miou: Any, clean: Any) -> np.ndarray:
    """``(...)`` RR of ``(..., L)`` mIoUs in [0, 1] at ``L`` severities against the same model's clean
    ``(...)`` mIoU: ``sum miou / (L * clean)``; NaN where the clean mIoU is 0 or NaN."""
    m, c = np.asarray(miou, dtype=np.float64), np.asarray(clean, dtype=np.float64)
    if m.ndim < 1 or m.shape[-1] < 1 or m.shape[:-1] != c.shape:
        raise ValueError(f"resilience_rate: mIoU shape {m.shape} does not match clean shape {c.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, m.sum(axis=-1) / (m.shape[-1] * np.where(c > 0, c, 1.0)), np.nan)


@dataclass(frozen=True)
class RobustnessScores:
    """One model's Robo3D scores (fractions: 1.0 = 100 %): ``ce`` and ``rr`` per condition, their means."""

    ce: dict[str, float]
    rr: dict[str, float]
    mce: float
    mrr: float


def robo3d_scores(
    miou: Mapping[str, Sequence[float]], clean: float, base: Mapping[str, Sequence[float]]
) -> RobustnessScores:
    """Scores of a model from its mIoU per condition (``{"fog": [mIoU at each severity], ...}``, in [0, 1]),
    its clean mIoU and the baseline's mIoU at the same conditions and severities. ``mCE``/``mRR`` are the
    plain means over the conditions (NaN when one is NaN)."""
    if set(miou) != set(base) or not miou:
        raise ValueError(f"robo3d_scores: conditions {sorted(miou)} and baseline's {sorted(base)} differ")
    ce = {i: float(corruption_error(miou[i], base[i])) for i in miou}
    rr = {i: float(resilience_rate(miou[i], clean)) for i in miou}
    return RobustnessScores(ce, rr, float(np.mean(list(ce.values()))), float(np.mean(list(rr.values()))))


def _scores(
    miou: np.ndarray, base: np.ndarray, groups: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CE ``(..., A, N)``, RR ``(..., A, N)``, mCE ``(..., A)``, mRR ``(..., A)`` from ``(..., A, 1 + L)``
    mIoUs (column 0 clean, then every condition-severity) of a model and of the baseline; ``groups[i]``:
    the columns of condition ``i``."""
    ce = np.stack([corruption_error(miou[..., g], base[..., g]) for g in groups], axis=-1)
    rr = np.stack([resilience_rate(miou[..., g], miou[..., 0]) for g in groups], axis=-1)
    return ce, rr, ce.mean(axis=-1), rr.mean(axis=-1)


@dataclass
class Robustness:
    """Robo3D scores of every backbone of a study, per rig (fractions in [0, 1]; CE 1.0 = 100 %).

    Attributes:
        baseline: the backbone the CEs are relative to (the study's random-init one).
        backbones, rigs: names, in order.
        levels: ``{condition: [severities]}`` in the order given; ``columns``: ``["clean", "fog-1", ...]``.
        miou: ``{backbone: (A, 1 + L)}`` estimates; ``miou_draws`` ``(D, A, 1 + L)`` bootstrap draws,
            ``miou_seeds`` ``(K, A, 1 + L)`` per probe seed.
        scenes: val scene count; ``draws`` bootstrap draws; ``seed`` their seed.
    """

    baseline: str
    backbones: list[str]
    rigs: list[str]
    levels: dict[str, list[int]]
    columns: list[str]
    miou: dict[str, np.ndarray]
    miou_draws: dict[str, np.ndarray]
    miou_seeds: dict[str, np.ndarray]
    scenes: int
    draws: int
    seed: int

    def _groups(self) -> list[np.ndarray]:
        return [
            np.array([self.columns.index(f"{c}-{sev}") for sev in sevs]) for c, sevs in self.levels.items()
        ]

    def scores(self, name: str, which: str = "point") -> dict[str, np.ndarray]:
        """``ce``/``rr`` ``(..., A, N)`` and ``mce``/``mrr`` ``(..., A)`` of backbone ``name``: of the
        estimates (``point``: no leading axis), of each bootstrap draw (``draws``: ``D``) or of each probe
        seed (``seeds``: ``K``), always against the baseline's value of the same draw or seed."""
        table = {"point": self.miou, "draws": self.miou_draws, "seeds": self.miou_seeds}[which]
        ce, rr, mce, mrr = _scores(table[name], table[self.baseline], self._groups())
        return {"ce": ce, "rr": rr, "mce": mce, "mrr": mrr}

    def intervals(self, name: str, level: float = 0.95) -> dict[str, np.ndarray]:
        """Percentile intervals ``(A, N, 2)`` of ``ce``/``rr``, ``(A, 2)`` of ``mce``/``mrr`` and
        ``(A, 1 + L, 2)`` of ``miou`` over the bootstrap draws."""
        out = {k: np.apply_along_axis(interval, 0, v, level) for k, v in self.scores(name, "draws").items()}
        out["miou"] = np.apply_along_axis(interval, 0, self.miou_draws[name], level)
        return {k: np.moveaxis(v, 0, -1) for k, v in out.items()}

    def _tree(self, values: np.ndarray, names: list[str] | None) -> dict[str, Any]:
        """``(A, [J,] ...)`` -> ``{rig: {names[j]: value}}`` (``{rig: value}`` without names); trailing
        axes (interval ends, probe seeds) as lists."""
        v = np.asarray(values, dtype=np.float64)
        if names is None:
            return {r: v[a].tolist() for a, r in enumerate(self.rigs)}
        return {r: {c: v[a, j].tolist() for j, c in enumerate(names)} for a, r in enumerate(self.rigs)}

    def to_dict(self) -> dict[str, Any]:
        """The ``robustness`` entry of ``results.json`` (fractions, CE 1.0 = 100 %; NaN where undefined):

        ``baseline``, ``conditions`` ``{name: [severities]}``, ``columns`` ``["clean", "fog-1", ...]``,
        ``val_scenes``, ``bootstrap_draws``; then per backbone and rig: ``miou[b][rig][column]``,
        ``ce[b][rig][condition]``, ``rr[b][rig][condition]``, ``mce[b][rig]``, ``mrr[b][rig]``, each also
        as ``<key>_intervals`` (``[lo, hi]``, 95 % paired scene bootstrap) and ``<key>_per_probe_seed``
        (one value per probe seed, against the baseline's probe of the same seed)."""
        conds = list(self.levels)
        rec: dict[str, Any] = {
            "baseline": self.baseline,
            "conditions": {c: list(s) for c, s in self.levels.items()},
            "columns": list(self.columns),
            "val_scenes": self.scenes,
            "bootstrap_draws": self.draws,
        }
        for n in self.backbones:
            point, seeds, iv = self.scores(n), self.scores(n, "seeds"), self.intervals(n)
            point["miou"], seeds["miou"] = self.miou[n], self.miou_seeds[n]
            for key, names in (("miou", self.columns), ("ce", conds), ("rr", conds), ("mce", None),
                               ("mrr", None)):  # fmt: skip
                rec.setdefault(key, {})[n] = self._tree(point[key], names)
                rec.setdefault(f"{key}_intervals", {})[n] = self._tree(iv[key], names)
                rec.setdefault(f"{key}_per_probe_seed", {})[n] = self._tree(
                    np.moveaxis(seeds[key], 0, -1), names
                )
        return rec


def _seed_mean_draws(cms: np.ndarray, weights: np.ndarray, seed_picks: np.ndarray) -> np.ndarray:
    """``(D, A, M)`` bootstrap mIoUs of ``(P, K, A, M, S, C, C)`` confusion matrices: scenes weighted by
    ``weights (D, S)``, pretraining seeds picked by ``seed_picks (D, P)``, then averaged with the probe
    seeds."""
    P, K, A, M, S, C, _ = cms.shape
    flat = cms.astype(np.float64).reshape(P * K * A * M, S, C * C)
    per = np.empty((len(weights), P, K, A, M))
    for start in range(0, len(weights), 100):
        w = weights[start : start + 100]
        boot = np.einsum("ds,msc->dmc", w, flat, optimize=True)
        per[start : start + 100] = miou_of(boot.reshape(len(w), P, K, A, M, C, C))
    picked = np.take_along_axis(per, seed_picks[:, :, None, None, None], axis=1)
    with _nan_means():
        return np.nanmean(picked, axis=(1, 2))


def robustness_study(
    clean: Mapping[str, np.ndarray],
    conditioned: Mapping[str, np.ndarray],
    columns: Sequence[str],
    levels: Mapping[str, Sequence[int]],
    rigs: Sequence[str],
    baseline: str,
    draws: int = 2000,
    seed: int = 0,
) -> Robustness:
    """Scores of every backbone from its int confusion matrices: ``clean[name]`` ``(P, K, A, S, C, C)``
    (probe of rig a on rig a's clean val split, per val scene) and ``conditioned[name]``
    ``(P, K, A, L, S, C, C)`` (the same probe on rig a's val split under each of ``columns``, e.g.
    ``"fog-1"``, the ``<condition>-<severity>`` of ``levels``). Every backbone has the same shapes."""
    names = list(clean)
    if baseline not in clean or set(conditioned) != set(names):
        raise ValueError(f"robustness_study: baseline {baseline!r} or conditioned backbones missing")
    want = [f"{c}-{s}" for c, sevs in levels.items() for s in sevs]
    if sorted(want) != sorted(columns) or len(set(columns)) != len(columns):
        raise ValueError(f"robustness_study: columns {list(columns)} do not match the levels {dict(levels)}")
    full = {n: np.concatenate([clean[n][:, :, :, None], conditioned[n]], axis=3) for n in names}
    shapes = {v.shape[:5] for v in full.values()}
    if len(shapes) != 1:
        raise ValueError(f"robustness_study: confusion matrices of different shapes: {shapes}")
    P, K, A, M, S = shapes.pop()
    if A != len(rigs) or M != 1 + len(columns):
        raise ValueError(
            f"robustness_study: {A} rigs x {M} columns, expected {len(rigs)} x {1 + len(columns)}"
        )
    rng = np.random.default_rng([seed, 11])
    weights = np.stack([np.bincount(rng.integers(0, S, S), minlength=S) for _ in range(draws)]).astype(float)
    seed_picks = rng.integers(0, P, (draws, P)) if P > 1 else np.zeros((draws, 1), dtype=np.int64)
    point, boot, seeds = {}, {}, {}
    for n, cms in full.items():
        per_seed = miou_of(cms.sum(axis=4))  # (P, K, A, M), as the study's cell estimates
        point[n], seeds[n] = per_seed.mean(axis=(0, 1)), per_seed.mean(axis=0)
        boot[n] = _seed_mean_draws(cms, weights, seed_picks)
    return Robustness(
        baseline, names, list(rigs), {c: list(s) for c, s in levels.items()}, [CLEAN, *columns],
        point, boot, seeds, S, draws, seed,
    )  # fmt: skip
