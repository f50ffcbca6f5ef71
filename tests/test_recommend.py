"""The verdict rules of tpqp.recommend, on hand-made bench rows and on small stacks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tpqp
from tpqp.recommend import bootstrap_ci, family, recommend


def row(backend, seed=0, scenario="s", **changes):
    """A completed bench row of a backend that converged and passed every certificate."""
    base = {
        "scenario": scenario, "backend": backend, "profile": "default", "seed": seed,
        "steps": 100, "dt": 0.05, "status": "completed", "message": "", "solved_rate": 1.0,
        "failures": 0, "converged": True, "time_to_converge_s": 2.0, "final_error_1": 1e-4,
        "final_error_2": 1e-4, "safety_violation": 0.0, "worst_margin_task": "",
        "worst_margin": math.nan, "max_speed": 0.5, "saturated_steps": 0, "max_jump": 0.1,
        "max_jump_action": math.nan, "max_jump_activation": 0.1, "warm_median_s": 1e-4,
        "warm_p95_s": 2e-4, "warm_max_s": 3e-4, "cold_median_s": 1e-4, "cold_p95_s": 2e-4,
        "build_median_s": 1e-4, "ratio_to_baseline": 1.0, "baseline": "hqp-daqp",
        "cert_samples": 5, "cert_passed": 5, "cert_worst_gap": 1e-7, "wall_s": 1.0,
    }  # fmt: skip
    base.update(changes)
    return base


def seeds(backend, times, **changes):
    return [row(backend, seed=k, warm_median_s=t, **changes) for k, t in enumerate(times)]


def test_family_by_name():
    assert [family(b) for b in ("tp", "hqp-daqp", "daqp-hier", "icat", "weighted-osqp")] == [
        "strict",
        "strict",
        "strict",
        "regularized",
        "soft",
    ]


def test_bootstrap_ci_against_a_direct_resampling():
    values = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0]
    median, low, high = bootstrap_ci(values, resamples=4000, seed=3)
    assert median == 3.0
    # an independent resampling with another seed: the percentile bounds of the
    # median of 7 values are order statistics, the same with any large sample
    rng = np.random.default_rng(11)
    draws = np.median(rng.choice(values, size=(20000, 7)), axis=1)
    assert low == pytest.approx(np.quantile(draws, 0.025))
    assert high == pytest.approx(np.quantile(draws, 0.975))
    assert bootstrap_ci([2.0]) == (2.0, 2.0, 2.0)
    assert all(math.isnan(v) for v in bootstrap_ci([math.nan]))


def test_a_backend_failing_a_certificate_is_never_fastest_certified():
    rows = seeds("daqp-hier", [1e-5] * 5, cert_passed=4, cert_worst_gap=3.7e-2)
    rows += seeds("hqp-daqp", [5e-5, 5.1e-5, 5.2e-5, 4.9e-5, 5e-5])
    rows += seeds("tp", [9e-5, 9.1e-5, 9.2e-5, 8.9e-5, 9e-5])
    verdict = recommend(rows).verdicts["s"]
    assert verdict.best["strict"] == "hqp-daqp"
    assert "daqp-hier" in verdict.excluded and "certificates" in verdict.excluded["daqp-hier"]
    assert any("certificates" in f for f in verdict.flags["daqp-hier"])
    assert "tp" not in verdict.tied["strict"]  # 9e-5 vs 5e-5, no overlap


def test_overlapping_intervals_are_tied_not_ranked():
    rows = seeds("hqp-daqp", [1.0e-4, 1.2e-4, 0.9e-4, 1.1e-4, 1.3e-4])
    rows += seeds("hqp-quadprog", [1.05e-4, 1.25e-4, 0.95e-4, 1.15e-4, 1.35e-4])
    rows += seeds("hqp-osqp", [5e-4, 5.2e-4, 4.9e-4, 5.1e-4, 5.3e-4])
    verdict = recommend(rows).verdicts["s"]
    assert verdict.best["strict"] == "hqp-daqp"
    assert verdict.tied["strict"] == ["hqp-quadprog"]
    assert "tied with hqp-quadprog" in verdict.headline()


def test_non_converged_safety_violation_and_failures_are_excluded_with_reasons():
    rows = seeds("tp", [1e-5] * 5, safety_violation=0.3)
    rows += seeds("hqp-highs", [2e-5] * 5, failures=3, message="step 4: highs returned failed")
    rows += seeds("hqp-osqp", [3e-5] * 4) + [row("hqp-osqp", seed=4, converged=False)]
    rows += seeds("hqp-daqp", [9e-5] * 5)
    verdict = recommend(rows).verdicts["s"]
    assert verdict.best["strict"] == "hqp-daqp"
    assert "safety" in verdict.excluded["tp"]
    assert "solver failures" in verdict.excluded["hqp-highs"]
    assert "converge" in verdict.excluded["hqp-osqp"]
    assert any("highs returned failed" in f for f in verdict.flags["hqp-highs"])


def test_soft_backends_are_ranked_apart_and_only_when_converged():
    rows = seeds("hqp-daqp", [9e-5] * 5)
    # soft: certificate gaps are expected and not held against it
    rows += seeds("weighted-daqp", [2e-5] * 5, cert_passed=0, cert_worst_gap=0.5)
    rows += seeds("weighted-osqp", [1e-5] * 5, converged=False)
    rows += seeds("icat", [5e-5] * 5, cert_passed=2)
    verdict = recommend(rows).verdicts["s"]
    assert verdict.best["strict"] == "hqp-daqp"
    assert verdict.best["regularized/soft"] == "weighted-daqp"
    assert "weighted-osqp" in verdict.excluded
    assert "icat" not in verdict.excluded


def test_failed_runs_are_named_with_their_reason():
    rows = seeds("hqp-daqp", [9e-5] * 2)
    rows.append(row("hqp-scs", status="error", message="step 3: ValueError: boom"))
    verdict = recommend(rows).verdicts["s"]
    assert verdict.excluded["hqp-scs"] == "no run completed"
    assert any("ValueError: boom" in f for f in verdict.flags["hqp-scs"])


def test_smoothest_among_converged_and_the_why_sentence():
    rows = seeds("hqp-daqp", [9e-5] * 3, max_jump_action=0.37, max_jump=0.37)
    rows += seeds("icat", [9e-5] * 3, max_jump_action=0.01, max_jump=0.01)
    rows += seeds("weighted-daqp", [9e-5] * 3, max_jump=0.0, converged=False)
    verdict = recommend(rows).verdicts["s"]
    assert verdict.smoothest[0] == "icat"  # weighted did not converge: not a candidate
    assert any("37x smaller" in w for w in verdict.why)


def test_exploding_jump_is_flagged():
    rows = []
    for b in ("hqp-daqp", "hqp-quadprog", "icat"):
        rows += seeds(b, [1e-4] * 2, max_jump=0.5)
    rows += seeds("hqp-highs", [1e-4] * 2, max_jump=1.48e3)
    flags = recommend(rows).verdicts["s"].flags
    assert any("largest jump" in f for f in flags["hqp-highs"])
    assert "hqp-daqp" not in flags


def test_across_scenarios_geometric_mean_of_ratios():
    rows = seeds("hqp-daqp", [1e-4] * 3, scenario="a") + seeds("tp", [2e-4] * 3, scenario="a")
    rows += seeds("hqp-daqp", [4e-4] * 3, scenario="b") + seeds("tp", [1e-4] * 3, scenario="b")
    rows += seeds("hqp-osqp", [1e-5] * 3, scenario="a")  # absent from b: not ranked overall
    result = recommend(rows)
    overall = result.overall
    scores = dict((b, s) for b, s, _, _ in overall.ranking["strict"])
    # hqp-daqp: ratios 1e-4/1e-5 and 4e-4/1e-4 -> sqrt(10 * 4); tp: sqrt(20 * 1)
    assert scores["hqp-daqp"] == pytest.approx(math.sqrt(40.0))
    assert scores["tp"] == pytest.approx(math.sqrt(20.0))
    assert overall.best["strict"] == "tp" and result.best == "tp"
    assert "hqp-osqp" in overall.excluded


def test_bad_arguments_raise_tpqp_errors():
    with pytest.raises(tpqp.TpqpError, match="criteria"):
        recommend([row("tp")], criteria="fast")
    with pytest.raises(tpqp.TpqpError, match="no stack"):
        recommend([])
    with pytest.raises(tpqp.BackendNotFound):
        recommend([[tpqp.Level(np.eye(2), np.ones(2))]], candidates=["nope"])


def test_on_stacks_certified_strict_backends_and_a_soft_one():
    rng = np.random.default_rng(4)
    stacks = []
    for _ in range(6):
        J1, J2 = rng.standard_normal((2, 4)), rng.standard_normal((3, 4))
        stacks.append(
            [tpqp.Level(J1, rng.uniform(-1, 1, 2)), tpqp.Level(J2, rng.uniform(-1, 1, 3))]
        )
    result = recommend(stacks, candidates=["tp", "hqp-daqp", "weighted-daqp"], repeats=2)
    verdict = result.verdicts["stacks"]
    records = verdict.records
    # 2 + 3 rows on 4 variables: level 2 conflicts with level 1; the strict
    # answers are lexicographic optima, the weighted one trades level 1 away
    assert records["tp"].cert_passed == 6 and records["hqp-daqp"].cert_passed == 6
    assert records["weighted-daqp"].cert_passed < 6
    assert verdict.best["strict"] in ("tp", "hqp-daqp")
    assert verdict.best["regularized/soft"] == "weighted-daqp"
