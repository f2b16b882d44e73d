"""The paper's three claims, reproduced on synthetic base learners (no RL involved).

Every selector in model_selectors.py plays against learners whose expected reward is a known
function of their own number of plays (synthetic_learners.py), so regret and allocation are exact:

  1. resource allocation: D3RB's fractions n_i/T against (1/d_i)^2 / sum_j (1/d_j)^2;
  2. non-stationarity: an early leader (plateau 0.6) against a late climber (0 -> 0.9);
  3. self-model selection: M copies of a learner that fails with probability gamma;
  4. regret against T, next to the shape of D3RB's bound d* M sqrt(T) + d*^2 sqrt(M T);
  5. late bloomers: a learner flat at 0.02 for D plays, then climbing to 0.9, against plateaus
     (M = 2 with D = 60, 200, 300, 500; and a five-agent version), the short-horizon-bias test;
  6. well-separated agents: plateaus (or fast curves) far apart from the start, where a
     selector should stop playing the beaten ones early (trend_halving with and without
     --early-stop beside the others).

Tables go to stdout, one PNG per experiment and results.json to --out-dir.

    python scripts/synthetic_benchmark.py                # all four, about 2 minutes
    python scripts/synthetic_benchmark.py --quick        # smaller, under 20 s (the tests use it)
"""

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from model_selectors import SELECTORS, make_selector, selector_param_names  # noqa: E402
from synthetic_learners import (  # noqa: E402
    FailingLearner,
    LearningCurveLearner,
    RegretCoefficientLearner,
    well_separated_suites,
)

EXPERIMENTS = (1, 2, 3, 4, 5, 6)


@dataclass
class Args:
    out_dir: str = "runs/synthetic_benchmark"
    """folder for the PNGs and results.json (created if missing)"""
    quick: bool = False
    """smaller horizons, seeds and trials: the whole benchmark in under 20 s (for the tests)"""
    experiments: tuple[int, ...] = EXPERIMENTS
    """which experiments to run (1 allocation, 2 non-stationarity, 3 self-model selection, 4 regret vs T, 5 late bloomers, 6 well-separated agents)"""
    selectors: tuple[str, ...] = tuple(SELECTORS)
    """selectors compared in experiments 1, 2 and 4 (experiment 3 always uses d3rb)"""
    seed: int = 0
    """base seed; seed k of an experiment uses seed + k for both the learners' rewards and the selector"""
    num_seeds: int | None = None
    """seeds per selector in experiments 1, 2 and 4 (default 8, 8, 3; with --quick 1, 2, 1)"""
    trials: int | None = None
    """trials per (M, gamma) cell in experiment 3 (default 50; 4 with --quick)"""
    # selector constants; None keeps each selector's own default (the scripts' --selector-* flags do the same)
    c: float | None = None
    """confidence-width constant c of the d3rb family, ed2rb and classic"""
    delta: float | None = None
    """confidence parameter delta of the d3rb family, ed2rb, classic and ucb"""
    d_min: float | None = None
    """initial / minimum regret coefficient of the d3rb family and ed2rb"""
    window: int | None = None
    """episodes in the recent statistics of d3rb_budget and trend_halving"""
    warmup: float | None = None
    """share of the horizon played in turn before d3rb_budget judges any agent"""
    commit: float | None = None
    """last share of the horizon d3rb_budget gives to its best recent agent"""
    eta: int | None = None
    """successive_halving keeps the best 1/eta at each rung"""
    early_stop: bool = False
    """trend_halving drops a clearly beaten agent once 1/eta of a rung has passed (the scripts' --selector-early-stop)"""


def paper_d_min(args) -> float:
    """d_min for the theory's regret coefficients: --d-min, or D3RB's own default."""
    return args.d_min if args.d_min is not None else 1.0


def fail(msg: str):
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(2)


def build_selector(name, num_agents, seed, horizon, args, fixed_agent=0):
    """make_selector with only the shared hyper-parameters this selector takes."""
    offered = {"c": args.c, "delta": args.delta, "d_min": args.d_min, "horizon": horizon, "agent": fixed_agent,
               "window": args.window, "warmup": args.warmup, "commit": args.commit, "eta": args.eta,
               "early_stop": args.early_stop}
    accepted = selector_param_names(name)
    return make_selector(name, num_agents, seed=seed,
                         **{k: v for k, v in offered.items() if k in accepted and v is not None})


def simulate(selector_name, learners, horizon, seed, args, fixed_agent=0):
    """One trial: T rounds of sample -> play -> update. Returns the chosen agent and the expected
    reward of that play for every round, and the selector (for its final stats)."""
    rng = np.random.default_rng(seed)
    for learner in learners:
        learner.reset(rng)
    selector = build_selector(selector_name, len(learners), seed, horizon, args, fixed_agent)
    choices = np.empty(horizon, dtype=np.int64)
    expected = np.empty(horizon)
    for t in range(horizon):
        selector.set_progress(t / horizon)
        agent = selector.sample()
        reward = learners[agent].play(rng)
        selector.update(agent, reward)
        choices[t] = agent
        expected[t] = learners[agent].last_mean
    return choices, expected, selector


def solo_regret_curve(learner, horizon, v_star):
    """Cumulative pseudo-regret of the learner played alone for 1..horizon rounds."""
    return np.cumsum(v_star - learner.mean_curve(horizon))


def markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def mean_sd(values, fmt="{:.1f}"):
    values = np.asarray(values, dtype=np.float64)
    return f"{fmt.format(values.mean())} ± {fmt.format(values.std())}"


def selector_label(name, fixed_agent, labels):
    return f"fixed ({labels[fixed_agent]})" if name == "fixed" else name


# ---------------------------------------------------------------------------------------------
# The learner suites. v* is the best expected reward any learner of the suite can reach.
# ---------------------------------------------------------------------------------------------
def allocation_suite():
    """Two well-specified learners (regret d*sqrt(n), d = 0.3 and 0.9) and two that plateau
    below v* = 0.9 (misspecified: their regret grows linearly, about 0.3 n and 0.6 n)."""
    learners = [
        RegretCoefficientLearner(d=0.3, v_star=0.9),
        RegretCoefficientLearner(d=0.9, v_star=0.9),
        LearningCurveLearner(lo=0.1, hi=0.6, tau=20),
        LearningCurveLearner(lo=0.0, hi=0.3, tau=20),
    ]
    labels = ["regret d=0.3", "regret d=0.9", "plateau 0.6", "plateau 0.3"]
    return learners, labels


def nonstationary_suite():
    """An early leader that climbs from 0.3 to its 0.6 plateau within ~30 plays, and a climber
    stuck at 0 for its first 40 plays that then rises to 0.9 (0.89 by its 100th play)."""
    learners = [
        LearningCurveLearner(lo=0.3, hi=0.6, tau=10),
        LearningCurveLearner(lo=0.0, hi=0.9, tau=10, delay=40),
    ]
    return learners, ["leader (plateau 0.6)", "climber (0 -> 0.9)"]


GOOD_PLATEAU, BAD_PLATEAU = 0.9, 0.1


def failing_suite(num_agents, gamma):
    """M independent copies of a learner that, with probability gamma per trial, stays at 0.1;
    otherwise it climbs from 0.1 to 0.9 (time constant 10 plays)."""
    return [
        FailingLearner(
            good=LearningCurveLearner(lo=BAD_PLATEAU, hi=GOOD_PLATEAU, tau=10),
            bad=LearningCurveLearner(lo=BAD_PLATEAU, hi=BAD_PLATEAU, tau=10),
            gamma=gamma,
        )
        for _ in range(num_agents)
    ]


def v_star_of(learners):
    return max(learner.v_star for learner in learners)


def best_solo(learners, horizon):
    v_star = v_star_of(learners)
    regrets = [learner.expected_regret(horizon, v_star) for learner in learners]
    return int(np.argmin(regrets)), float(min(regrets))


# ---------------------------------------------------------------------------------------------
# Experiment 1: resource allocation
# ---------------------------------------------------------------------------------------------
def experiment_allocation(args, horizon, seeds, out_dir):
    learners, labels = allocation_suite()
    num_agents, v_star = len(learners), v_star_of(learners)
    best_agent, best_regret = best_solo(learners, horizon)
    fractions, regrets = {}, {}
    d3rb_rows = []  # per seed: realised fractions, d_hat, true regret coefficients
    for name in args.selectors:
        fractions[name], regrets[name] = [], []
        for k in range(seeds):
            choices, expected, selector = simulate(name, learners, horizon, args.seed + k, args, best_agent)
            counts = np.bincount(choices, minlength=num_agents)
            fractions[name].append(counts / horizon)
            regrets[name].append(float(np.sum(v_star - expected)))
            if name == "d3rb":
                # regret coefficient d_T^i = max(Regret_T^i / sqrt(n_T^i), d_min): a learner's
                # expected reward depends only on its own plays, so Regret_T^i is exact
                true_d = np.array([
                    max(learner.expected_regret(int(n), v_star) / math.sqrt(n), paper_d_min(args)) if n > 0 else paper_d_min(args)
                    for learner, n in zip(learners, counts)
                ])
                d3rb_rows.append((counts / horizon, selector.stats()["d_hat"], true_d))

    print(f"\n## Experiment 1: resource allocation (T = {horizon}, {seeds} seeds, v* = {v_star})\n")
    header = ["selector"] + [f"n_i/T {label}" for label in labels] + ["regret", "regret / best solo"]
    rows = []
    for name in args.selectors:
        mean_fractions = np.mean(fractions[name], axis=0)
        rows.append(
            [selector_label(name, best_agent, labels)]
            + [f"{f:.3f}" for f in mean_fractions]
            + [mean_sd(regrets[name]), f"{np.mean(regrets[name]) / best_regret:.2f}"]
        )
    print(markdown_table(header, rows))
    print(f"\nBest solo learner: {labels[best_agent]}, expected regret over T = {horizon} rounds: {best_regret:.1f}.")

    result = {
        "horizon": horizon,
        "seeds": seeds,
        "labels": labels,
        "best_solo": {"agent": best_agent, "regret": best_regret},
        "fractions": {k: np.mean(v, axis=0).tolist() for k, v in fractions.items()},
        "regret_mean": {k: float(np.mean(v)) for k, v in regrets.items()},
    }
    if d3rb_rows:
        realised = np.array([r[0] for r in d3rb_rows])
        d_hat = np.array([r[1] for r in d3rb_rows])
        true_d = np.array([r[2] for r in d3rb_rows])

        def theorem(d):  # (1/d_i)^2 / sum_j (1/d_j)^2, per seed
            inv_sq = 1.0 / d**2
            return inv_sq / inv_sq.sum(axis=1, keepdims=True)

        from_d_hat, from_true_d = theorem(d_hat), theorem(true_d)
        print(f"\nD3RB against the resource-allocation theorem (means over {seeds} seeds; d_min = {paper_d_min(args)}):\n")
        header = ["learner", "n_i/T", "d̂_i (final)", "(1/d̂)² share", "true d_T^i", "(1/d)² share"]
        rows = [
            [labels[i], f"{realised[:, i].mean():.3f}", f"{d_hat[:, i].mean():.2f}", f"{from_d_hat[:, i].mean():.3f}",
             f"{true_d[:, i].mean():.2f}", f"{from_true_d[:, i].mean():.3f}"]
            for i in range(num_agents)
        ]
        print(markdown_table(header, rows))
        err_hat = np.abs(realised - from_d_hat).max(axis=1).mean()
        err_true = np.abs(realised - from_true_d).max(axis=1).mean()
        print(f"\nLargest |n_i/T - prediction| per seed, averaged: {err_hat:.3f} with d̂, {err_true:.3f} with the true coefficients.")
        result["d3rb"] = {
            "realised": realised.mean(axis=0).tolist(),
            "d_hat": d_hat.mean(axis=0).tolist(),
            "share_from_d_hat": from_d_hat.mean(axis=0).tolist(),
            "true_d": true_d.mean(axis=0).tolist(),
            "share_from_true_d": from_true_d.mean(axis=0).tolist(),
        }

    fig, axes = plt.subplots(1, 2 if d3rb_rows else 1, figsize=(13 if d3rb_rows else 7, 4.5), squeeze=False)
    ax = axes[0, 0]
    width = 0.8 / num_agents
    x = np.arange(len(args.selectors))
    for i, label in enumerate(labels):
        ax.bar(x + (i - (num_agents - 1) / 2) * width, [np.mean(fractions[n], axis=0)[i] for n in args.selectors],
               width, label=label)
    ax.set_xticks(x, [selector_label(n, best_agent, labels) for n in args.selectors], rotation=30, ha="right")
    ax.set_ylabel("fraction of rounds n_i / T")
    ax.set_title(f"Realised allocation, T = {horizon}")
    ax.legend(fontsize=8)
    if d3rb_rows:
        ax = axes[0, 1]
        x = np.arange(num_agents)
        ax.bar(x - 0.27, realised.mean(axis=0), 0.27, label="realised n_i/T")
        ax.bar(x, from_d_hat.mean(axis=0), 0.27, label="(1/d̂_i)² / Σ(1/d̂_j)²")
        ax.bar(x + 0.27, from_true_d.mean(axis=0), 0.27, label="(1/d_i)² / Σ(1/d_j)², true d")
        ax.set_xticks(x, labels, rotation=15)
        ax.set_title("D3RB against the resource-allocation theorem")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "exp1_resource_allocation.png"), dpi=110)
    plt.close(fig)
    return result


def late_bloomer_suite(delay: int, num_agents: int = 2):
    """A climber flat at 0.02 for `delay` plays that then rises to 0.9 (tau = 80 plays), against
    learners that reach their plateau fast: 0.55 (M = 2), or 0.55, 0.45, 0.35, 0.25 (M = 5).
    The climber is agent 0."""
    climber = LearningCurveLearner(lo=0.02, hi=0.9, tau=80, delay=delay)
    plateaus = [0.55, 0.45, 0.35, 0.25][: num_agents - 1]
    learners = [climber] + [LearningCurveLearner(lo=0.3 * p, hi=p, tau=10) for p in plateaus]
    labels = [f"climber (flat {delay} plays)"] + [f"plateau {p}" for p in plateaus]
    return learners, labels


# ---------------------------------------------------------------------------------------------
# Experiment 5: late bloomers (short-horizon bias)
# ---------------------------------------------------------------------------------------------
LATE_BLOOMER_DELAYS = (60, 200, 300, 500)


def experiment_late_bloomer(args, horizon, seeds, out_dir):
    """Climber's share of the last quarter and the regret, per selector, for M = 2 at each delay
    D and for M = 5 (horizon 2.5 T) at D = 200 and 300."""
    cells = [(2, d, horizon) for d in LATE_BLOOMER_DELAYS] + [(5, d, int(2.5 * horizon)) for d in (200, 300)]
    shares, regrets = {}, {}
    for num_agents, delay, t_max in cells:
        learners, _ = late_bloomer_suite(delay, num_agents)
        v_star = v_star_of(learners)
        last_quarter = slice(3 * t_max // 4, t_max)
        for name in args.selectors:
            key = (name, num_agents, delay)
            shares[key], regrets[key] = [], []
            for k in range(seeds):
                choices, expected, _ = simulate(name, learners, t_max, args.seed + k, args, 0)
                shares[key].append(float((choices[last_quarter] == 0).mean()))
                regrets[key].append(float(np.sum(v_star - expected)))
    print(f"\n## Experiment 5: late bloomers (M = 2: T = {horizon}; M = 5: T = {int(2.5 * horizon)}; {seeds} seeds)\n")
    header = ["selector"] + [f"M={m} D={d}: share / regret" for m, d, _ in cells]
    rows = [[name] + [f"{np.mean(shares[(name, m, d)]):.2f} / {np.mean(regrets[(name, m, d)]):.0f}"
                      for m, d, _ in cells] for name in args.selectors]
    print(markdown_table(header, rows))
    print("\nShare: the climber's share of the last quarter of the rounds (1 = all of them); regret against v* = 0.9.")
    return {
        "horizon": horizon, "seeds": seeds, "cells": [[m, d, t] for m, d, t in cells],
        "climber_share_last_quarter": {f"{n}|M={m}|D={d}": float(np.mean(v)) for (n, m, d), v in shares.items()},
        "regret_mean": {f"{n}|M={m}|D={d}": float(np.mean(v)) for (n, m, d), v in regrets.items()},
    }


# ---------------------------------------------------------------------------------------------
# Experiment 6: well-separated agents
# ---------------------------------------------------------------------------------------------
def experiment_well_separated(args, horizon, seeds, out_dir):
    """Mean regret per selector on each suite; trend_halving also with early_stop."""
    variants = [(name, args) for name in args.selectors]
    if "trend_halving" in args.selectors and not args.early_stop:
        variants.append(("trend_halving, early stop", replace(args, early_stop=True)))
    regrets = {}
    for suite, learners in well_separated_suites().items():
        v_star = v_star_of(learners)
        for label, run_args in variants:
            name = label.split(",")[0]
            regrets[(label, suite)] = [float(np.sum(v_star - simulate(name, learners, horizon, args.seed + k,
                                                                      run_args)[1])) for k in range(seeds)]
    suites = list(well_separated_suites())
    print(f"\n## Experiment 6: well-separated agents (T = {horizon}, {seeds} seeds, mean regret ± sd)\n")
    rows = [[label] + [mean_sd(regrets[(label, s)], "{:.0f}") for s in suites] for label, _ in variants]
    print(markdown_table(["selector"] + suites, rows))
    return {"horizon": horizon, "seeds": seeds,
            "regret_mean": {f"{label}|{s}": float(np.mean(v)) for (label, s), v in regrets.items()}}


# ---------------------------------------------------------------------------------------------
# Experiment 2: non-stationarity (early leader vs late climber)
# ---------------------------------------------------------------------------------------------
def experiment_nonstationary(args, horizon, seeds, out_dir):
    learners, labels = nonstationary_suite()
    climber = 1
    v_star = v_star_of(learners)
    best_agent, best_regret = best_solo(learners, horizon)
    num_bins = 30
    last_quarter = slice(3 * horizon // 4, horizon)
    shares, regrets, climber_plays, share_curves = {}, {}, {}, {}
    for name in args.selectors:
        shares[name], regrets[name], climber_plays[name], share_curves[name] = [], [], [], []
        for k in range(seeds):
            choices, expected, _ = simulate(name, learners, horizon, args.seed + k, args, best_agent)
            is_climber = choices == climber
            shares[name].append(float(is_climber[last_quarter].mean()))
            regrets[name].append(float(np.sum(v_star - expected)))
            climber_plays[name].append(int(is_climber.sum()))
            share_curves[name].append([b.mean() for b in np.array_split(is_climber, num_bins)])

    print(f"\n## Experiment 2: non-stationarity (T = {horizon}, {seeds} seeds, v* = {v_star})\n")
    header = ["selector", "climber share, last quarter", "min over seeds", "climber plays n_2", "regret"]
    rows = [
        [selector_label(name, best_agent, labels), f"{np.mean(shares[name]):.3f}", f"{np.min(shares[name]):.3f}",
         mean_sd(climber_plays[name], "{:.0f}"), mean_sd(regrets[name])]
        for name in args.selectors
    ]
    print(markdown_table(header, rows))
    print(f"\nBest solo learner: {labels[best_agent]}, expected regret {best_regret:.1f}; "
          f"the leader alone would cost {learners[0].expected_regret(horizon, v_star):.1f}.")

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    plays = np.arange(1, 201)
    for learner, label in zip(learners, labels):
        axes[0].plot(plays, [learner.mean(n) for n in plays], label=label)
    axes[0].set_xlabel("the learner's own plays n")
    axes[0].set_ylabel("expected reward")
    axes[0].set_title("Learning curves")
    axes[0].legend()
    centres = (np.arange(num_bins) + 0.5) * horizon / num_bins
    for name in args.selectors:
        axes[1].plot(centres, np.mean(share_curves[name], axis=0), label=selector_label(name, best_agent, labels))
    axes[1].axvspan(3 * horizon / 4, horizon, color="grey", alpha=0.15, label="last quarter")
    axes[1].set_xlabel("round t")
    axes[1].set_ylabel(f"share of rounds given to the climber (bins of {horizon // num_bins})")
    axes[1].set_title("Who adapts to the late climber?")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "exp2_nonstationarity.png"), dpi=110)
    plt.close(fig)
    return {
        "horizon": horizon,
        "seeds": seeds,
        "labels": labels,
        "climber_share_last_quarter": {k: float(np.mean(v)) for k, v in shares.items()},
        "climber_share_last_quarter_per_seed": shares,
        "regret_mean": {k: float(np.mean(v)) for k, v in regrets.items()},
    }


# ---------------------------------------------------------------------------------------------
# Experiment 3: self-model selection
# ---------------------------------------------------------------------------------------------
def experiment_self_selection(args, horizon, trials, out_dir, gammas=(0.3, 0.5, 0.7), max_agents=6, delta=0.05):
    # a trial "reaches the good plateau" when D3RB's mean expected reward over the last quarter
    # of rounds is above the midpoint between the failed (0.1) and the good (0.9) plateau
    threshold = (GOOD_PLATEAU + BAD_PLATEAU) / 2
    last_quarter = slice(3 * horizon // 4, horizon)
    success = np.zeros((len(gammas), max_agents))
    any_good = np.zeros((len(gammas), max_agents))
    for g, gamma in enumerate(gammas):
        for m in range(1, max_agents + 1):
            learners = failing_suite(m, gamma)
            for k in range(trials):
                # seed k draws the same fates for the first agents whatever M is, so M + 1 agents
                # are M agents plus one more
                _, expected, _ = simulate("d3rb", learners, horizon, args.seed + k, args)
                success[g, m - 1] += expected[last_quarter].mean() > threshold
                any_good[g, m - 1] += any(not learner.failed for learner in learners)
    success /= trials
    any_good /= trials
    prescribed = [math.ceil(math.log(delta) / math.log(gamma)) for gamma in gammas]

    print(f"\n## Experiment 3: self-model selection with D3RB (T = {horizon}, {trials} trials per cell)\n")
    print(f"Success: D3RB's mean expected reward over the last quarter > {threshold:.1f} "
          f"(good plateau {GOOD_PLATEAU}, failed {BAD_PLATEAU}). Any good: fraction of trials in which at least "
          "one of the M learners did not fail, the realised counterpart of 1-γ^M.\n")
    header = ["M"] + [f"γ={gamma}: success / any good / 1-γ^M" for gamma in gammas]
    rows = [
        [m] + [f"{success[g, m - 1]:.2f} / {any_good[g, m - 1]:.2f} / {1 - gamma**m:.2f}" for g, gamma in enumerate(gammas)]
        for m in range(1, max_agents + 1)
    ]
    print(markdown_table(header, rows))
    print(f"\nM = ⌈log δ / log γ⌉ for δ = {delta}: "
          + ", ".join(f"γ={gamma}: M={m}" + ("" if m <= max_agents else f" (beyond the M ≤ {max_agents} run here)")
                      for gamma, m in zip(gammas, prescribed)))

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ms = np.arange(1, max_agents + 1)
    for g, gamma in enumerate(gammas):
        line, = ax.plot(ms, success[g], "o-", label=f"D3RB, γ={gamma}")
        ax.plot(ms, 1 - gamma**ms, "--", color=line.get_color(), label=f"1-γ^M, γ={gamma}")
        if prescribed[g] <= max_agents:
            ax.axvline(prescribed[g], color=line.get_color(), alpha=0.3, lw=3)
    ax.axhline(1 - delta, color="k", lw=0.8, ls=":", label=f"1-δ, δ={delta}")
    ax.set_xlabel("number of identical base learners M")
    ax.set_ylabel("fraction of trials reaching the good plateau")
    ax.set_title(f"Self-model selection (T = {horizon}; shaded: M = ⌈log δ/log γ⌉)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "exp3_self_model_selection.png"), dpi=110)
    plt.close(fig)
    return {
        "horizon": horizon,
        "trials": trials,
        "gammas": list(gammas),
        "success": success.tolist(),
        "any_good": any_good.tolist(),
        "prescribed_M": prescribed,
    }


# ---------------------------------------------------------------------------------------------
# Experiment 4: regret against T
# ---------------------------------------------------------------------------------------------
def experiment_regret_vs_horizon(args, max_horizon, seeds, out_dir):
    learners, labels = allocation_suite()
    num_agents, v_star = len(learners), v_star_of(learners)
    checkpoints = [t for t in (250, 500, 1000, 2000, 5000, 10000, 20000, 50000) if t < max_horizon] + [max_horizon]
    best_agent, _ = best_solo(learners, max_horizon)
    # every selector but Corral is anytime, so one run of max_horizon rounds gives its regret at
    # each checkpoint; Corral is tuned to its horizon and reads its curve along a max_horizon run
    curves = {}
    for name in args.selectors:
        curves[name] = []
        for k in range(seeds):
            _, expected, _ = simulate(name, learners, max_horizon, args.seed + k, args, best_agent)
            cumulative = np.cumsum(v_star - expected)
            curves[name].append([cumulative[t - 1] for t in checkpoints])
    # d* = min_i max_{t <= T} d_t^i of the learners played alone; the bound's O() constant set to 1
    solo = [solo_regret_curve(learner, max_horizon, v_star) for learner in learners]
    n = np.arange(1, max_horizon + 1)
    d_star = np.array([
        min(np.max(np.maximum(curve[:t] / np.sqrt(n[:t]), paper_d_min(args))) for curve in solo) for t in checkpoints
    ])
    bound = d_star * num_agents * np.sqrt(checkpoints) + d_star**2 * np.sqrt(num_agents * np.array(checkpoints))

    def slope(values):  # log-log slope over the checkpoints T >= 1000
        use = np.array(checkpoints) >= min(1000, checkpoints[-2])
        return float(np.polyfit(np.log(np.array(checkpoints)[use]), np.log(np.maximum(values, 1e-9))[use], 1)[0])

    print(f"\n## Experiment 4: regret against T (experiment 1's suite, {seeds} seeds, mean pseudo-regret)\n")
    header = ["selector"] + [f"T={t}" for t in checkpoints] + ["log-log slope"]
    rows = []
    for name in args.selectors:
        mean_curve = np.mean(curves[name], axis=0)
        rows.append([selector_label(name, best_agent, labels)] + [f"{v:.1f}" for v in mean_curve] + [f"{slope(mean_curve):.2f}"])
    rows.append(["bound d*M√T + d*²√(MT)"] + [f"{v:.0f}" for v in bound] + [f"{slope(bound):.2f}"])
    print(markdown_table(header, rows))
    print(f"\nd* = min_i max_t max(Regret_t^i/√t, d_min) of the learners played alone = {d_star[-1]:.2f}, M = {num_agents}; "
          f"the bound's O() constant is set to 1. Corral is tuned to T = {max_horizon} and read along that run; "
          "the others are anytime.")

    fig, ax = plt.subplots(figsize=(7, 5))
    for name in args.selectors:
        ax.loglog(checkpoints, np.mean(curves[name], axis=0), "o-", ms=3, label=selector_label(name, best_agent, labels))
    ax.loglog(checkpoints, bound, "k--", label="d*M√T + d*²√(MT) (constant 1)")
    ax.loglog(checkpoints, np.array(checkpoints) * (v_star - 0.6), "k:", lw=0.8, label="linear, (v* - 0.6) T")
    ax.set_xlabel("T (rounds)")
    ax.set_ylabel("pseudo-regret after T rounds")
    ax.set_title("Regret against T")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "exp4_regret_vs_T.png"), dpi=110)
    plt.close(fig)
    return {
        "checkpoints": checkpoints,
        "seeds": seeds,
        "regret_mean": {k: np.mean(v, axis=0).tolist() for k, v in curves.items()},
        "bound": bound.tolist(),
        "d_star": d_star.tolist(),
    }


if __name__ == "__main__":
    args = tyro.cli(Args)
    # check every input before the first round is played
    bad = [e for e in args.experiments if e not in EXPERIMENTS]
    if bad or not args.experiments:
        fail(f"--experiments must be a non-empty subset of {' '.join(map(str, EXPERIMENTS))}, got {' '.join(map(str, args.experiments))}")
    bad = [s for s in args.selectors if s not in SELECTORS]
    if bad or not args.selectors:
        fail(f"unknown selector(s) {', '.join(bad) or '(none given)'}; valid choices: {', '.join(SELECTORS)}")
    if args.num_seeds is not None and args.num_seeds < 1:
        fail(f"--num-seeds must be >= 1, got {args.num_seeds}")
    if args.trials is not None and args.trials < 1:
        fail(f"--trials must be >= 1, got {args.trials}")
    try:
        for name in args.selectors + ("d3rb",):
            build_selector(name, 2, 0, 10, args)
    except ValueError as err:
        fail(f"{err} (check --c, --delta, --d-min)")
    if os.path.exists(args.out_dir) and not os.path.isdir(args.out_dir):
        fail(f"--out-dir {args.out_dir} exists and is not a folder")
    os.makedirs(args.out_dir, exist_ok=True)

    # experiment 2 keeps T = 3000 even with --quick: with the default c, δ and d_min, D3RB flags
    # the leader only after ~700 plays of each learner (t ~ 1400)
    if args.quick:
        seeds = {1: 1, 2: 2, 4: 1, 5: 1, 6: 1}
        horizons = {1: 1000, 2: 3000, 3: 1000, 4: 2000, 5: 1000, 6: 1000}
    else:
        seeds = {1: 8, 2: 8, 4: 3, 5: 8, 6: 8}
        horizons = {1: 3000, 2: 3000, 3: 1000, 4: 20000, 5: 4000, 6: 3000}
    if args.num_seeds is not None:
        seeds = dict.fromkeys(seeds, args.num_seeds)
    trials = args.trials or (4 if args.quick else 50)
    print(f"# Synthetic benchmark{' (--quick)' if args.quick else ''}: selectors {', '.join(args.selectors)}; "
          f"c = {args.c or 'own default'}, δ = {args.delta or 'own default'}, "
          f"d_min = {args.d_min or 'own default'}; base seed {args.seed}")
    results = {"args": asdict(args)}
    start = time.perf_counter()
    timings = {}
    for experiment in sorted(set(args.experiments)):
        t0 = time.perf_counter()
        if experiment == 1:
            results["experiment1"] = experiment_allocation(args, horizons[1], seeds[1], args.out_dir)
        elif experiment == 2:
            results["experiment2"] = experiment_nonstationary(args, horizons[2], seeds[2], args.out_dir)
        elif experiment == 3:
            results["experiment3"] = experiment_self_selection(args, horizons[3], trials, args.out_dir)
        elif experiment == 4:
            results["experiment4"] = experiment_regret_vs_horizon(args, horizons[4], seeds[4], args.out_dir)
        elif experiment == 5:
            results["experiment5"] = experiment_late_bloomer(args, horizons[5], seeds[5], args.out_dir)
        else:
            results["experiment6"] = experiment_well_separated(args, horizons[6], seeds[6], args.out_dir)
        timings[f"experiment{experiment}"] = round(time.perf_counter() - t0, 2)
    results["wall_time_s"] = timings
    with open(os.path.join(args.out_dir, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    print(f"\nWall time: {time.perf_counter() - start:.1f} s ("
          + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + f"); figures and results.json in {args.out_dir}")
