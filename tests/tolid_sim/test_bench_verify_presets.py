"""bench/verify_presets.py: the depth-mix comparison of two corpora's verify figures (hand-computed cases)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location(
        "bench_verify_presets", REPO / "bench" / "verify_presets.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _errors(z, rel, ok=None, view=None, incidence=None) -> dict[str, np.ndarray]:
    z, rel = np.asarray(z, float), np.asarray(rel, float)
    ok = np.ones(len(z), bool) if ok is None else np.asarray(ok, bool)
    view = np.zeros(len(z), np.int64) if view is None else np.asarray(view)
    incidence = np.full(len(z), 10.0) if incidence is None else np.asarray(incidence, float)
    return {"z": z, "rel": rel, "abs": rel * z, "ok": ok, "view": view, "incidence": incidence}


def test_weighted_quantile_by_hand(bench):
    x = np.array([3.0, 1.0, 2.0, 4.0])
    # cumulative weights in order 1, 2, 3, 4: 1, 1, 1, 7 -> half of 10 is first reached at 4
    assert bench.weighted_quantile(x, np.array([1.0, 1.0, 1.0, 7.0]), 0.5) == 4.0
    assert bench.weighted_quantile(x, np.ones(4), 0.5) == 2.0
    assert np.isnan(bench.weighted_quantile(x, np.zeros(4), 0.5))


def test_mix_weights_give_the_reference_shares(bench):
    m = bench.MIX_MIN_POINTS
    own = _errors([1.0] * 3 * m + [10.0] * m, [0.01] * 4 * m)  # 3/4 near, 1/4 far
    reference = _errors([1.0, 10.0, 10.0, 10.0, np.nan], [0.01] * 5)  # 1/4 near, 3/4 far; NaN: no depth
    w, _ = bench.mix_weights(own, reference)
    near, far = w[: 3 * m].sum(), w[3 * m :].sum()
    assert near / (near + far) == pytest.approx(0.25)
    one = _errors([1.0], [0.01])
    lacking, _ = bench.mix_weights(_errors([1.0] * m + [100.0] * m, [0.01] * 2 * m), one)
    assert lacking[0] > 0 and lacking[-1] == 0.0  # a cell the reference lacks
    assert bench.mix_weights(_errors([np.nan] + [1.0] * m, [0.01] * (m + 1)), one)[0][0] == 0.0
    sparse, ref_w = bench.mix_weights(_errors([1.0] * m + [10.0] * (m - 1), [0.01] * (2 * m - 1)), reference)
    assert sparse[0] > 0 and (sparse[m:] == 0).all()  # a cell of fewer than MIX_MIN_POINTS is left out,
    assert ref_w.tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]  # of the reference too (and its point without depth)


def test_mix_weights_match_incidence_as_well_as_depth(bench):
    """Same depth, half the points oblique here and a quarter in the reference: once weighted the oblique
    ones hold 1/4 of the weight, as in the reference."""
    m = bench.MIX_MIN_POINTS
    own = _errors([10.0] * 4 * m, [0.01] * 4 * m, incidence=[10.0] * 2 * m + [75.0] * 2 * m)
    reference = _errors([10.0] * 4, [0.01] * 4, incidence=[10.0, 10.0, 10.0, 75.0])
    w, _ = bench.mix_weights(own, reference)
    assert w[2 * m :].sum() / w.sum() == pytest.approx(0.25)


def test_near_surfaces_raise_the_pooled_p99_but_not_the_one_at_the_reference_mix(bench):
    """Same error at each depth in both corpora (1 % at 10 m, 5 % at 2 m): the one with more near points
    reads a higher pooled p99, and exactly the reference's at the reference's depth mix."""
    reference = _errors([10.0] * 990 + [2.0] * 10, [0.01] * 990 + [0.05] * 10, view=np.arange(1000) % 4)
    crowded = _errors([10.0] * 500 + [2.0] * 500, [0.01] * 500 + [0.05] * 500, view=np.arange(1000) % 4)
    assert bench.figures(crowded)[1] == pytest.approx(5.0)
    assert bench.figures(reference)[1] == pytest.approx(1.0)
    rows = bench.at_reference_mix(crowded, reference, np.random.default_rng(0))
    median, p99, agreement = rows
    assert p99[0] == pytest.approx(1.0) and p99[1] == pytest.approx(1.0)
    assert median[0] == pytest.approx(10.0) and median[1] == pytest.approx(10.0)  # 1 % of 10 m, in cm
    assert agreement[0] == agreement[1] == 100.0
    assert p99[2] <= 0.0 <= p99[3]  # the interval of the difference holds 0


def test_a_worse_projection_shows_at_the_reference_mix(bench):
    """Twice the error at every depth reads twice the p99 at the reference's mix, outside the interval."""
    z = np.r_[np.full(500, 10.0), np.full(500, 30.0)]
    rng = np.random.default_rng(1)
    rel = np.abs(rng.normal(0.0, 0.005, len(z)))
    reference = _errors(z, rel, view=np.arange(len(z)) % 8)
    worse = _errors(z, 2 * rel, ok=np.arange(len(z)) % 50 != 0, view=np.arange(len(z)) % 8)
    median, p99, agreement = bench.at_reference_mix(worse, reference, np.random.default_rng(0))
    assert p99[0] == pytest.approx(2 * p99[1])
    assert p99[2] > 0  # the whole interval of the difference above 0
    assert agreement[0] == pytest.approx(98.0) and agreement[3] < 0


def test_compared_points_are_verifys_and_a_corpus_matches_itself(bench, tmp_path):
    """The per-point figures pooled are verify's own "all cameras" figures, and a corpus at its own mix
    reads its own figures with an interval of the difference around 0."""
    from tolid_sim.testing import tiny_rig, write_tiny_corpora
    from tolid_sim.verify import verify_corpus

    rig = tiny_rig("semantickitti", camera_scale=0.25)
    root = write_tiny_corpora(tmp_path, [rig], frames=2)[rig.name]
    pooled = verify_corpus(root).consistency["all cameras"]
    e = bench.compared_points(root)
    assert len(e["rel"]) == pooled["n_compared"] > 1000
    median, p99, agreement = bench.figures(e)
    assert median == pytest.approx(100 * pooled["median_abs_depth_error_m"], abs=1e-3)
    assert p99 == pytest.approx(100 * pooled["p99_rel_depth_error"], rel=1e-2)
    assert agreement == pytest.approx(100 * pooled["class_agreement"])
    assert np.isfinite(e["incidence"]).all() and (e["incidence"] <= 90).all()
    assert e["moving"].any() and len(e["stored"]) > 0  # fewer: as stored, many fall off edges or behind
    for own, there, lo, hi in bench.at_reference_mix(e, e, np.random.default_rng(0)):
        assert own == pytest.approx(there) and lo <= 0.0 <= hi
