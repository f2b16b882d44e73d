"""Selection without the exploration tax: the default command with --shared-policy, real runs, beside
the single runs a PPO user would make instead and the independent default command.

With --shared-policy every candidate trains one policy (ppo_shared_policy.SharedPolicyCandidate),
so its episodes depend on every rule the selector chose: such a run cannot be replayed from solo
traces, and every cell here is a real run. The other rows come from the committed traces that
scripts/selection_benchmark.py scores (docs/alternatives_benchmark.json, made with
`--task alternatives` and `--task step_size`): the independent default command (replayed exactly),
CleanRL's default config alone and the KL-adaptive step size alone, and the paper's five rates
alone, which set the normalisation (1 = the best of them alone, 0 = the worst).

    python scripts/shared_policy_benchmark.py --runs --jobs 2 --seeds 1 2 3     # real runs, hours of CPU
    python scripts/shared_policy_benchmark.py                                    # score what is traced

A finished run's rounds (and its summary's figures) are kept in benchmark_traces/shared_policy/,
which is committed: the table outlives the machine. A run stopped part-way resumes from its
checkpoint; a finished one is not run again.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import tyro

import selection_benchmark as grid

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import ppo_command_line  # noqa: E402

ROWS = ("the default command", "CleanRL default alone", "KL-adaptive alone", "lr 1e-4 alone",
        "the default command, round robin")
LR_1E4 = 1e-4  # the third default candidate, traced alone in the step-size grid
# each set-up over the default candidates: its flags, and the name of its traces' folder and scores
# (the default rules with CleanRL's log-std of 0, as these traces were run; the default command now
# starts its policy's log-std at ppo_command_line.DEFAULT_LOG_STD_INIT: scripts/zoo_benchmark.py scores it)
RULES = ["--agents", *ppo_command_line.DEFAULT_RULES]
SETUPS = {"shared_policy": ["--shared-policy", *RULES],  # under the default selector
          "holdout": ["--shared-policy", *RULES, "--selector", "holdout"],  # each update's rule chosen on held-out data
          # the same, on the mean estimate of the last 20 updates, the rule chosen then updating on the whole rollout
          "holdout_window20_refit": ["--shared-policy", *RULES, "--selector", "holdout", "--holdout-window", "20",
                                     "--holdout-refit"]}


@dataclass
class Args:
    setup: str = "shared_policy"
    """shared_policy (the default command), holdout (--selector holdout) or holdout_window20_refit; traced and scored apart"""
    envs: list[str] = field(default_factory=lambda: list(grid.BROAD_ENVS))
    """environment ids (Walker2d and Ant are held out and refused)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5])
    """seeds"""
    runs: bool = False
    """make the missing real runs first (otherwise only score the traces there are)"""
    jobs: int = 2
    """runs at a time, each with one torch thread"""
    total_timesteps: int = 1_000_000
    """the budget of every run (the traces it is compared with are of 1M steps)"""
    runs_dir: Optional[str] = None
    """where the real runs go (None: runs/<setup>_benchmark)"""
    traces_dir: Optional[str] = None
    """where each finished run's rounds are kept, committed (None: benchmark_traces/<setup>)"""
    compare_with: str = os.path.join(REPO, "docs", "alternatives_benchmark.json")
    """the scored traces of the other rows (scripts/selection_benchmark.py --task alternatives)"""
    shared_policy_scores: str = os.path.join(REPO, "docs", "shared_policy_benchmark.json")
    """with --setup holdout: the default command's scored cells, a row beside it"""
    out: Optional[str] = None
    """the scores, per cell and summarised (None: docs/<setup>_benchmark.json)"""
    reps: int = 2000
    """bootstrap resamples"""


def trace_file(args: Args, env_id: str, seed: int) -> str:
    return os.path.join(args.traces_dir, env_id, f"seed{seed}.csv.gz")


def run_folder(args: Args, env_id: str, seed: int) -> str:
    return os.path.join(args.runs_dir, env_id, f"seed{seed}")


def keep_trace(args: Args, env_id: str, seed: int, folder: str) -> None:
    """A finished run's rounds.csv (in `folder`), with its summary's figures on the first line."""
    summary = json.load(open(os.path.join(folder, "summary.json")))
    figures = {"flags": SETUPS[args.setup], "total_timesteps": args.total_timesteps, "wall_time_s": summary["wall_time_s"],
               "kept_agent_learned_share": summary["kept_agent_learned_share"],
               "recommended_label": summary["recommended_label"], "agent_labels": summary["agent_labels"],
               "fractions": [a["fraction"] for a in summary["agents"]],
               "step_shares": [a["steps"] / summary["global_step"] for a in summary["agents"]]}
    if "rule_choice" in summary:  # --selector holdout: how its decisions went, without every decision
        figures["rule_choice"] = {k: v for k, v in summary["rule_choice"].items() if k != "decisions"}
    grid.keep_run_trace(trace_file(args, env_id, seed), folder, figures)


def run_job(args: Args, env_id: str, seed: int) -> tuple:
    """selection_benchmark.run_jobs' job for one cell: a new run, or the stopped one resumed;
    its trace is kept once it finishes."""
    folder = run_folder(args, env_id, seed)
    cmd = grid.start_or_resume([sys.executable, grid.PPO_SCRIPT, "--env-id", env_id, "--seed", str(seed),
                                "--total-timesteps", str(args.total_timesteps), "--torch-threads", "1",
                                "--runs-dir", folder, "--no-progress", *SETUPS[args.setup]], folder, 1)
    return (f"{env_id} seed {seed}", cmd, os.path.join(folder, "log.txt"),
            lambda: keep_trace(args, env_id, seed, grid.finished_run(folder)))


# each set-up's own row in the tables
SETUP_ROW = {"shared_policy": "shared policy", "holdout": "holdout", "holdout_window20_refit": "holdout, window 20, refit"}


def score(args: Args) -> dict:
    measured = SETUP_ROW[args.setup]
    beside = {}  # the default command's cells, beside another set-up
    if args.setup != "shared_policy" and os.path.exists(args.shared_policy_scores):
        beside = {(c["env"], c["seed"]): c["raw"]["shared policy"]
                  for c in json.load(open(args.shared_policy_scores))["cells"]}
    compared = json.load(open(args.compare_with))
    others = {(c["env"], c["seed"]): c for c in compared["cells"]}
    comparison_rates = compared["args"]["learning_rates"]  # the order of each cell's solo_final
    cells = []
    for env_id in args.envs:
        for seed in args.seeds:
            path = trace_file(args, env_id, seed)
            if not os.path.exists(path) or (env_id, seed) not in others or \
                    (args.setup != "shared_policy" and (env_id, seed) not in beside):
                continue
            figures, rounds = grid.read_run_trace(path)
            other = others[(env_id, seed)]
            low, high = min(other["solo_final"]), max(other["solo_final"])
            alone = other["solo_final"][comparison_rates.index(LR_1E4)]
            raw = {measured: grid.final_return(rounds, args.total_timesteps),
                   **({"shared policy": beside[(env_id, seed)]} if args.setup != "shared_policy" else {}),
                   **{row: alone if row == "lr 1e-4 alone" else other["runs"][row]["final_return"] for row in ROWS}}
            alone_by_rule = [raw["CleanRL default alone"], raw["KL-adaptive alone"], raw["lr 1e-4 alone"]]
            cells.append({"env": env_id, "seed": seed, "raw": raw,
                          "score": {k: (v - low) / (high - low) for k, v in raw.items()},
                          "learned_share": figures["kept_agent_learned_share"], "wall_time_s": figures["wall_time_s"],
                          **({"rule_choice": figures["rule_choice"]} if "rule_choice" in figures else {}),
                          "step_shares": figures["step_shares"], "recommended": figures["recommended_label"],
                          "choice": choice(rounds, alone_by_rule, args.total_timesteps)})
    return {"setup": args.setup, "cells": cells, **summarise(cells, args.reps, measured)}


# The default candidates' rules, in the order of the default command's --agents, and each one's row alone
RULE_ROWS = ("CleanRL default alone", "KL-adaptive alone", "lr 1e-4 alone")
QUARTERS = 4


def choice(rounds: list[dict], alone_by_rule: list[float], total_timesteps: int) -> dict:
    """Which rule the run applied most in the second half of its budget, against the rule whose
    run alone ended best; and the share of rounds of each rule in each quarter of the budget."""
    late = [r["agent"] for r in rounds if r["global_step"] > total_timesteps / 2]
    counts = np.bincount(late, minlength=len(alone_by_rule)) if late else np.zeros(len(alone_by_rule), int)
    applied, best = int(np.argmax(counts)), int(np.argmax(alone_by_rule))
    mix = []
    for q in range(QUARTERS):
        inside = [r["agent"] for r in rounds
                  if q * total_timesteps / QUARTERS < r["global_step"] <= (q + 1) * total_timesteps / QUARTERS]
        shares = np.bincount(inside, minlength=len(alone_by_rule)) / max(len(inside), 1)
        mix.append([float(x) for x in shares])
    spread = max(alone_by_rule) - min(alone_by_rule)
    return {"applied_most_late": applied, "best_alone": best, "right": applied == best,
            # how far the applied rule's run alone ended below the best one's, as a share of their spread
            "shortfall": (alone_by_rule[best] - alone_by_rule[applied]) / spread if spread > 0 else 0.0,
            "mix_by_quarter": mix}


def others_of(measured: str) -> list[str]:
    """The rows a set-up's row is compared with: the default command where it is another set-up."""
    return [*(["shared policy"] if measured != "shared policy" else []), *ROWS]


def summarise(cells: list[dict], reps: int, measured: str = "shared policy") -> dict:
    others = others_of(measured)
    setups = [measured, *others]
    groups = {"seeds 1-3": [c for c in cells if c["seed"] <= 3], "seeds 4-5": [c for c in cells if c["seed"] >= 4],
              "all": cells}
    iqm = grid.iqm_by_group(groups, setups, reps)
    paired = {}
    for row in others:
        mean, ci, above, n = grid.paired_difference(
            grid.by_env(cells, lambda c, row=row: c["score"][measured] - c["score"][row]), reps)
        paired[row] = {"mean": mean, "ci": ci, "higher_on": above, "cells": n}
    envs = list(dict.fromkeys(c["env"] for c in cells))
    raw_means = {env: {s: float(np.mean([c["raw"][s] for c in cells if c["env"] == env])) for s in setups}
                 for env in envs}
    score_means = {env: {s: float(np.mean([c["score"][s] for c in cells if c["env"] == env])) for s in setups}
                   for env in envs}
    wins = [env for env in envs if raw_means[env][measured] >=
            max(raw_means[env]["CleanRL default alone"], raw_means[env]["KL-adaptive alone"])]
    choices = [c["choice"] for c in cells]
    accuracy = {"right": int(sum(c["right"] for c in choices)), "cells": len(choices),
                "random_pick": 1 / len(RULE_ROWS),
                "mean_shortfall": float(np.mean([c["shortfall"] for c in choices])) if choices else None,
                "random_pick_shortfall": float(np.mean([np.mean([(max(alone) - a) / (max(alone) - min(alone))
                                                                 for a in alone]) for alone in
                                                        ([c["raw"][row] for row in RULE_ROWS] for c in cells)
                                                        if max(alone) > min(alone)])) if cells else None,
                "mix_by_quarter": [[float(np.mean([c["mix_by_quarter"][q][k] for c in choices]))
                                    for k in range(len(RULE_ROWS))] for q in range(QUARTERS)] if choices else None}
    told_apart = [c["rule_choice"]["separated_share"] for c in cells if "rule_choice" in c]
    return {"measured": measured, "iqm": iqm, "paired": paired, "raw_means": raw_means, "score_means": score_means,
            "raw_at_least_the_better_single_run": wins, "choice_accuracy": accuracy,
            "separated_share_mean": float(np.mean(told_apart)) if told_apart else None,
            "learned_share_min": min((c["learned_share"] for c in cells), default=None)}


NAMES = {"shared policy": "**the default command, `--shared-policy`** (the default candidates; real runs)",
         "holdout": "**`--selector holdout`**, each update's rule chosen on held-out data (real runs)",
         "holdout, window 20, refit": "**`--selector holdout --holdout-window 20 --holdout-refit`** (real runs)",
         "the default command": "independent agents, `--no-shared-policy` (replayed)",
         "CleanRL default alone": "CleanRL's default config alone", "KL-adaptive alone": "KL-adaptive step size alone",
         "lr 1e-4 alone": "lr 1e-4 alone",
         "the default command, round robin": "the default candidates, round robin (the grid; replayed)"}


# how the paired lines name the set-up measured
SHORT_NAMES = {"shared policy": "the default command", "holdout": "`--selector holdout`",
               "holdout, window 20, refit": "`--selector holdout --holdout-window 20 --holdout-refit`"}


def raw(value: float) -> str:
    """A raw return as the tables print it: whole numbers, one decimal below 100."""
    return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.1f}"


def markdown(result: dict) -> str:
    measured = result.get("measured", "shared policy")
    setups = [measured, *others_of(measured)]
    names = dict(NAMES)
    if measured != "shared policy":
        names["shared policy"] = "the default command, `--shared-policy` (real runs)"
    envs = list(result["raw_means"])
    seeds = {env: sorted(c["seed"] for c in result["cells"] if c["env"] == env) for env in envs}
    lines = ["Mean raw final return (the episodes that end in the last 5% of 1M steps), per env over its seeds:", "",
             "| run | " + " | ".join(f"{e} ({len(seeds[e])})" for e in envs) + " |",
             "|---|" + "---:|" * len(envs)]
    for s in setups:
        lines.append(f"| {names[s]} | " + " | ".join(raw(result['raw_means'][e][s]) for e in envs) + " |")
    lines.append("| CleanRL's published figure (its default config, 1M steps) | " + " | ".join(
        f"{grid.CLEANRL_PUBLISHED[e]:,}" if e in grid.CLEANRL_PUBLISHED else "–" for e in envs) + " |")
    lines += ["", "Normalised (1 = the best of the paper's five rates alone, 0 = the worst), IQM [95% interval]:", "",
              "| run | " + " | ".join(envs) + " | " + " | ".join(f"IQM {g}" for g in result["iqm"]) + " |",
              "|---|" + "---:|" * (len(envs) + len(result["iqm"]))]
    for s in setups:
        iqms = [f"{v[s]['iqm']:.2f} [{v[s]['ci'][0]:.2f}, {v[s]['ci'][1]:.2f}] ({v[s]['cells']})"
                for v in result["iqm"].values()]
        lines.append(f"| {names[s]} | " + " | ".join(f"{result['score_means'][e][s]:.2f}" for e in envs) + " | " +
                     " | ".join(iqms) + " |")
    short = SHORT_NAMES.get(measured, names[measured])
    lines += [""] + [f"- {short} minus {names[row]}: {p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}], "
                     f"higher on {p['higher_on']} of {p['cells']} cells" for row, p in result["paired"].items()]
    accuracy = result["choice_accuracy"]
    lines += ["", f"Choice: the rule applied most in the second half of the budget is the one whose run alone ended "
                  f"best on {accuracy['right']} of {accuracy['cells']} cells (a random pick: "
                  f"{accuracy['random_pick']:.0%}); it ended below the best alone by {accuracy['mean_shortfall']:.2f} "
                  f"of the three's spread on average (a random pick: {accuracy['random_pick_shortfall']:.2f})."]
    if result.get("separated_share_mean") is not None:
        lines[-1] += (f" The held-out comparison told the applied rule apart from every other one in "
                      f"{result['separated_share_mean']:.0%} of the updates (mean over the cells).")
    lines += ["", "Rule mix, share of rounds per quarter of the budget (mean over the cells):", "",
              "| quarter | " + " | ".join(names[row] for row in RULE_ROWS) + " |", "|---|" + "---:|" * len(RULE_ROWS)]
    for q, shares in enumerate(accuracy["mix_by_quarter"]):
        lines.append(f"| {q + 1} | " + " | ".join(f"{s:.2f}" for s in shares) + " |")
    return "\n".join(lines)


def main(args: Args) -> None:
    if args.setup not in SETUPS:
        sys.exit(f"error: unknown --setup {args.setup!r}; choose one of: {', '.join(SETUPS)}")
    args.runs_dir = args.runs_dir or f"runs/{args.setup}_benchmark"
    args.traces_dir = args.traces_dir or os.path.join(REPO, "benchmark_traces", args.setup)
    args.out = args.out or os.path.join(REPO, "docs", f"{args.setup}_benchmark.json")
    held_out = [e for e in args.envs if e.lower().startswith(grid.HELD_OUT)]
    if held_out:
        sys.exit(f"error: {', '.join(held_out)} are held out for verification; choose from {', '.join(grid.BROAD_ENVS)}")
    if args.runs:
        grid.run_jobs([run_job(args, e, s) for s in args.seeds for e in args.envs
                       if not os.path.exists(trace_file(args, e, s))], args.jobs)
    result = score(args)
    if not result["cells"]:
        sys.exit("error: no traced cell to score yet; make the runs with --runs")
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(markdown(result))


if __name__ == "__main__":
    main(tyro.cli(Args))
