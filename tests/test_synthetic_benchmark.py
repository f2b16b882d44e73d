"""scripts/synthetic_benchmark.py and synthetic_learners.py: the learners' exact regret and failure
rate, the --quick run's outputs, and the paper's non-stationarity claim on that run."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "scripts", "synthetic_benchmark.py")
PNGS = (
    "exp1_resource_allocation.png",
    "exp2_nonstationarity.png",
    "exp3_self_model_selection.png",
    "exp4_regret_vs_T.png",
)

from model_selectors import SELECTORS  # noqa: E402
from synthetic_learners import FailingLearner, LearningCurveLearner, RegretCoefficientLearner  # noqa: E402


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One --quick run shared by the tests below (it is the slow part of this file)."""
    cwd = tmp_path_factory.mktemp("quick")
    out_dir = cwd / "out"
    proc = subprocess.run(
        [sys.executable, SCRIPT, "--quick", "--out-dir", str(out_dir)],
        cwd=cwd, capture_output=True, text=True, timeout=120,
    )
    return proc, out_dir


def test_quick_run_writes_pngs_and_tables(quick_run):
    proc, out_dir = quick_run
    assert proc.returncode == 0, proc.stderr
    for name in PNGS:
        path = out_dir / name
        assert path.is_file(), f"missing {name}"
        with open(path, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n", f"{name} is not a PNG"
        assert path.stat().st_size > 10_000, f"{name} looks empty"
    for heading in ("Experiment 1", "Experiment 2", "Experiment 3", "Experiment 4", "Experiment 5", "Experiment 6"):
        assert f"## {heading}" in proc.stdout
    # every selector appears in the tables of experiments 1, 2 and 4
    results = json.loads((out_dir / "results.json").read_text())
    for key in ("experiment1", "experiment2"):
        assert set(results[key]["regret_mean"]) == set(SELECTORS)
    # the late-bloomer experiment: every selector at every (M, D) cell, shares in [0, 1]
    late = results["experiment5"]["climber_share_last_quarter"]
    cells = results["experiment5"]["cells"]
    assert [[m, d] for m, d, _ in cells] == [[2, 60], [2, 200], [2, 300], [2, 500], [5, 200], [5, 300]]
    assert set(late) == {f"{n}|M={m}|D={d}" for n in SELECTORS for m, d, _ in cells}
    assert all(0.0 <= v <= 1.0 for v in late.values())
    assert late["fixed|M=2|D=60"] == 1.0  # fixed plays agent 0, the climber, every round
    # well-separated agents: every selector on every suite, and trend_halving once more with early_stop
    separated = results["experiment6"]["regret_mean"]
    suites = {key.split("|")[1] for key in separated}
    assert len(suites) == 4
    assert {key.split("|")[0] for key in separated} == {*SELECTORS, "trend_halving, early stop"}
    assert all(v >= 0.0 for v in separated.values())
    # a fraction table sums to one per selector
    for name, fractions in results["experiment1"]["fractions"].items():
        assert sum(fractions) == pytest.approx(1.0), name


def test_quick_run_claim_d3rb_adapts_ucb_overcommits(quick_run):
    """Paper, step-size selection: UCB over-commits to the early leader, D3RB adapts to the climber."""
    proc, out_dir = quick_run
    assert proc.returncode == 0, proc.stderr
    shares = json.loads((out_dir / "results.json").read_text())["experiment2"]["climber_share_last_quarter"]
    assert shares["d3rb"] > 0.8, shares
    assert shares["ucb"] < 0.2, shares


@pytest.mark.parametrize("d, v_star", [(0.3, 0.9), (0.9, 0.9), (0.05, 0.5), (1.0, 1.0)])
def test_regret_coefficient_learner_regret_is_d_sqrt_n(d, v_star):
    learner = RegretCoefficientLearner(d=d, v_star=v_star)
    for n in (1, 2, 7, 100, 5000):
        assert abs(learner.expected_regret(n) - d * math.sqrt(n)) < 1e-9, n
    # the same sum accumulated through play(), which is what the benchmark adds up
    rng = np.random.default_rng(0)
    learner.reset(rng)
    regret = 0.0
    for n in range(1, 2001):
        reward = learner.play(rng)
        assert reward in (0.0, 1.0)
        regret += v_star - learner.last_mean
        if n in (1, 10, 2000):
            assert abs(regret - d * math.sqrt(n)) < 1e-9, n


@pytest.mark.parametrize("gamma", [0.0, 0.3, 0.5, 0.7, 1.0])
def test_failing_learner_fails_at_rate_gamma(gamma):
    good = LearningCurveLearner(lo=0.1, hi=0.9, tau=10)
    bad = LearningCurveLearner(lo=0.1, hi=0.1, tau=10)
    learner = FailingLearner(good=good, bad=bad, gamma=gamma)
    rng = np.random.default_rng(123)
    trials = 4000
    failures = 0
    for _ in range(trials):
        learner.reset(rng)
        failures += learner.failed
        assert learner.mean(50) == (bad if learner.failed else good).mean(50)
        assert learner.plays == 0
    tolerance = 4.0 * math.sqrt(gamma * (1.0 - gamma) / trials)  # 4 binomial standard deviations
    assert abs(failures / trials - gamma) <= tolerance


def test_bernoulli_rewards_have_the_curve_mean():
    learner = LearningCurveLearner(lo=0.3, hi=0.3, tau=1.0)
    rng = np.random.default_rng(5)
    learner.reset(rng)
    rewards = np.array([learner.play(rng) for _ in range(20000)])
    assert learner.plays == 20000
    assert abs(rewards.mean() - 0.3) < 4.0 * math.sqrt(0.3 * 0.7 / 20000)


def test_late_climber_curve():
    climber = LearningCurveLearner(lo=0.0, hi=0.9, tau=10, delay=40)
    assert climber.mean(40) == 0.0
    assert climber.mean(41) > 0.0
    assert 0.89 < climber.mean(100) <= 0.9
    assert climber.v_star == 0.9


def test_invalid_learners_are_rejected():
    with pytest.raises(ValueError, match="d must be"):
        RegretCoefficientLearner(d=0.95, v_star=0.9)
    with pytest.raises(ValueError, match="gamma"):
        FailingLearner(good=LearningCurveLearner(0, 1, 1), bad=LearningCurveLearner(0, 0, 1), gamma=1.5)
    with pytest.raises(ValueError, match="noise"):
        LearningCurveLearner(0, 1, 1, noise="poisson")


@pytest.mark.parametrize("flags, message", [
    (["--experiments", "7"], "--experiments"),
    (["--selectors", "d3rb", "thompson"], "valid choices: d3rb"),
    (["--delta", "1.5"], "delta"),
])
def test_bad_input_is_one_line_error_before_any_work(tmp_path, flags, message):
    out_dir = tmp_path / "out"
    proc = subprocess.run([sys.executable, SCRIPT, "--out-dir", str(out_dir)] + flags,
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], proc.stderr
    assert not out_dir.exists()
