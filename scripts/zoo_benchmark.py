"""What tuning finds: rl-zoo3's tuned PPO config of each env, run here alone, beside CleanRL's
default alone, the default command and its variants, and selection among published configs.

Set-ups, each a real 1M-step run per env and seed (`--setups`):
- `own`: the env's own preset (`--agents zoo:<Env>`, ppo_presets.py) alone, with `--eval-episodes
  10` (the mean action, as the zoo reports its figures): the run of a user who copies a tuned config;
- `loeo`: leave-one-env-out selection, independent agents (`--no-shared-policy`) under the default
  selector over CleanRL's default and the zoo configs of the *other* envs, never the env's own;
- `loeo_rr`: round robin over the same candidates (the grid at equal compute);
- `loeo_shared`: leave-one-env-out selection as `loeo`, with every candidate also learning from
  every other one's rollouts (`--share-rollouts`: off-policy, V-trace and the dual clip), so that
  candidates of other network and rollout shapes learn from the whole budget;
- `loeo_shared_1epoch`: as `loeo_shared`, with one epoch (`--share-epochs 1`) on each other
  candidate's rollout, so that what a candidate takes from the others weighs less than its own;
- `loeo_shared_better`: as `loeo_shared`, a candidate learning only from the rollouts of one
  whose last 10 episodes average at least its own (`--share-from better`);
- the default command's three rules on one policy with one setting changed from CleanRL's
  (DEFAULT_VARIANTS): `default_gamma999` and
  `default_gamma098`, a discount of 0.999 or 0.98 in place of 0.99; `default_logstd_m05`,
  `default_logstd_m1` and `default_logstd_m2`, the policy's log-std starting at -0.5, -1 or -2
  (the zoo's tuned configs all start at -2) in place of 0. The scorer also says which of these a
  user would take for each env, judged on the other envs only (leave-one-env-out).
The other rows come from committed traces: CleanRL's default alone (docs/alternatives_benchmark.json)
and the three rules on one policy with CleanRL's log-std of 0 (docs/shared_policy_benchmark.json);
`default_logstd_m05` is the default command. Walker2d and Ant are held out:
refused here, and their zoo configs are not presets.

    python scripts/zoo_benchmark.py --runs --jobs 2 --seeds 1 2 3     # real runs, hours of CPU
    python scripts/zoo_benchmark.py                                    # score what is traced

A finished run's rounds (and its summary's figures) are kept in benchmark_traces/zoo/, which is
committed. A run stopped part-way resumes from its checkpoint; a finished one is not run again.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field

import numpy as np
import tyro

import selection_benchmark as grid

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import ppo_command_line  # noqa: E402
import ppo_presets  # noqa: E402

# rl-zoo3's published figures for these configs at 1M steps (its benchmark.md: the mean action
# over its evaluation episodes, mean ± std); None where it publishes none for the env.
ZOO_PUBLISHED = {"HalfCheetah-v4": (5819.0, 664.0), "Hopper-v4": (2410.0, 10.0), "Swimmer-v4": (282.0, 10.0)}


def zoo_envs() -> list[str]:
    return [env for env in grid.BROAD_ENVS if ppo_presets.preset_name(f"zoo:{env}") is not None]


@dataclass
class Args:
    envs: list[str] = field(default_factory=zoo_envs)
    """environment ids: the benchmark's (Walker2d and Ant are held out and refused); `own` needs one with a zoo config"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5])
    """seeds"""
    setups: list[str] = field(default_factory=lambda: ["own"])
    """the set-ups to run: own, loeo, loeo_rr, loeo_shared, loeo_shared_1epoch, loeo_shared_better, default_gamma999, default_gamma098, default_logstd_m05, default_logstd_m1, default_logstd_m2 (scoring reads every traced one)"""
    runs: bool = False
    """make the missing real runs first (otherwise only score the traces there are)"""
    jobs: int = 2
    """runs at a time, each with one torch thread"""
    total_timesteps: int = 1_000_000
    """the budget of every run (the traces it is compared with are of 1M steps)"""
    eval_episodes: int = 10
    """episodes of the mean action played at the end of each run, as the zoo evaluates"""
    runs_dir: str = "runs/zoo_benchmark"
    """where the real runs go"""
    traces_dir: str = os.path.join(REPO, "benchmark_traces", "zoo")
    """where each finished run's rounds are kept (committed)"""
    alternatives: str = os.path.join(REPO, "docs", "alternatives_benchmark.json")
    """CleanRL's default alone, per cell (scripts/selection_benchmark.py --task alternatives)"""
    shared_policy: str = os.path.join(REPO, "docs", "shared_policy_benchmark.json")
    """the three default rules on one policy with the log-std from 0, per cell (scripts/shared_policy_benchmark.py)"""
    out: str = os.path.join(REPO, "docs", "zoo_benchmark.json")
    """the scores, per cell and summarised"""


# the default candidates' three rules on one policy with the log-std from 0 (CleanRL's), from
# docs/shared_policy_benchmark.json; its variants below change one setting each
ONE_POLICY = "one policy, log-std from 0"
DEFAULT_ROW = "one policy, log-std from -0.5: the default command"
# the three default rules on one policy with one setting changed: that setting, added to each rule
DEFAULT_VARIANTS = {"default_gamma999": "gamma=0.999", "default_gamma098": "gamma=0.98",
                    "default_logstd_m05": "log_std_init=-0.5", "default_logstd_m1": "log_std_init=-1",
                    "default_logstd_m2": "log_std_init=-2"}
SETUPS = ("own", "loeo", "loeo_rr", "loeo_shared", "loeo_shared_1epoch", "loeo_shared_better", *DEFAULT_VARIANTS)
# every set-up but `own` (selection among the published configs, and the one-policy variants): its row in the tables
SELECTION_ROWS = {"loeo": "leave-one-env-out selection", "loeo_shared": "leave-one-env-out, sharing rollouts",
                  "loeo_shared_1epoch": "sharing rollouts for one epoch",
                  "loeo_shared_better": "sharing the better candidates' rollouts",
                  "default_gamma999": "one policy, gamma 0.999",
                  "default_gamma098": "one policy, gamma 0.98",
                  "default_logstd_m05": DEFAULT_ROW,
                  "default_logstd_m1": "one policy, log-std from -1",
                  "default_logstd_m2": "one policy, log-std from -2", "loeo_rr": "round robin over them"}


# the default candidates' other two rules, each trained alone, and round robin over the three as
# independent agents (the grid at equal compute; docs/alternatives_benchmark.json, log-std 0)
SINGLE_RUNS = ("KL-adaptive alone", "lr 1e-4 alone", "the default command, round robin")


def preset(env_id: str) -> str:
    return ppo_presets.preset_name(f"zoo:{env_id}")


def loeo_candidates(env_id: str) -> list[str]:
    """CleanRL's default and every other benchmark env's zoo config: never the env's own (on an
    env without one, Pusher, all of them)."""
    return ["cleanrl", *(preset(other) for other in zoo_envs() if other != env_id)]


def setup_flags(setup: str, env_id: str, eval_episodes: int) -> list[str]:
    if setup == "own":
        return ["--agents", preset(env_id), "--eval-episodes", str(eval_episodes)]
    if setup in DEFAULT_VARIANTS:
        return ["--agents", *(f"{rule},{DEFAULT_VARIANTS[setup]}" for rule in ppo_command_line.DEFAULT_RULES)]
    flags = ["--no-shared-policy", "--agents", *loeo_candidates(env_id)]
    return flags + {"loeo": [], "loeo_rr": ["--selector", "round_robin"], "loeo_shared": ["--share-rollouts"],
                     "loeo_shared_1epoch": ["--share-rollouts", "--share-epochs", "1"],
                     "loeo_shared_better": ["--share-rollouts", "--share-from", "better"]}[setup]


def trace_file(args: Args, env_id: str, seed: int, setup: str = "own") -> str:
    name = f"seed{seed}.csv.gz" if setup == "own" else f"{setup}_seed{seed}.csv.gz"
    return os.path.join(args.traces_dir, env_id, name)


def run_folder(args: Args, env_id: str, seed: int, setup: str = "own") -> str:
    return os.path.join(args.runs_dir, env_id, f"seed{seed}" if setup == "own" else f"{setup}_seed{seed}")


def keep_trace(args: Args, env_id: str, seed: int, folder: str, setup: str = "own") -> None:
    """A finished run's rounds.csv, with its summary's figures (and its evaluation) on the first line."""
    summary = json.load(open(os.path.join(folder, "summary.json")))
    figures = {"preset": preset(env_id) if setup == "own" else None, "setup": setup,
               "agent_labels": summary["agent_labels"], "recommended_label": summary["recommended_label"],
               "fractions": [a["fraction"] for a in summary["agents"]], "total_timesteps": args.total_timesteps,
               "wall_time_s": summary["wall_time_s"], "eval": summary.get("eval"),
               "shared_updates": summary.get("agent_shared_updates")}
    grid.keep_run_trace(trace_file(args, env_id, seed, setup), folder, figures)


def run_job(args: Args, env_id: str, seed: int, setup: str = "own") -> tuple:
    folder = run_folder(args, env_id, seed, setup)
    cmd = grid.start_or_resume([sys.executable, grid.PPO_SCRIPT, "--env-id", env_id, "--seed", str(seed),
                                "--total-timesteps", str(args.total_timesteps), "--torch-threads", "1",
                                "--runs-dir", folder, "--no-progress",
                                *setup_flags(setup, env_id, args.eval_episodes)], folder, 1)
    return (f"{env_id} seed {seed} {setup}", cmd, os.path.join(folder, "log.txt"),
            lambda: keep_trace(args, env_id, seed, grid.finished_run(folder), setup))


def score(args: Args) -> dict:
    compared = json.load(open(args.alternatives))
    alternatives = {(c["env"], c["seed"]): c for c in compared["cells"]}
    alternative_rates = compared["args"]["learning_rates"]  # the order of each cell's solo_final
    shared = {(c["env"], c["seed"]): c for c in json.load(open(args.shared_policy))["cells"]}
    cells = []
    for env_id in args.envs:
        for seed in args.seeds:
            traced = any(os.path.exists(trace_file(args, env_id, seed, setup)) for setup in SETUPS)
            if not (traced or (env_id, seed) in alternatives or (env_id, seed) in shared):
                continue
            cell = {"env": env_id, "seed": seed}
            if os.path.exists(trace_file(args, env_id, seed)):
                figures, rounds = grid.read_run_trace(trace_file(args, env_id, seed))
                cell.update({"zoo alone": grid.final_return(rounds, args.total_timesteps),
                             "zoo alone, eval": (figures.get("eval") or {}).get("mean"),
                             "wall_time_s": figures["wall_time_s"]})
            if (env_id, seed) in alternatives:
                alternative = alternatives[(env_id, seed)]
                cell["CleanRL default alone"] = alternative["runs"]["CleanRL default alone"]["final_return"]
                for row in ("KL-adaptive alone", "the default command, round robin"):
                    cell[row] = alternative["runs"][row]["final_return"]
                cell["lr 1e-4 alone"] = alternative["solo_final"][alternative_rates.index(1e-4)]
            if (env_id, seed) in shared:
                cell[ONE_POLICY] = shared[(env_id, seed)]["raw"]["shared policy"]
            for setup, row in SELECTION_ROWS.items():
                if os.path.exists(trace_file(args, env_id, seed, setup)):
                    other_figures, other_rounds = grid.read_run_trace(trace_file(args, env_id, seed, setup))
                    cell[row] = grid.final_return(other_rounds, args.total_timesteps)
                    cell[f"{row}, kept"] = other_figures["recommended_label"]
            cells.append(cell)
    rows = ("zoo alone", "zoo alone, eval", "CleanRL default alone", *SINGLE_RUNS, ONE_POLICY,
            *SELECTION_ROWS.values())
    means = {}
    for env_id in dict.fromkeys(c["env"] for c in cells):
        mine = [c for c in cells if c["env"] == env_id]
        means[env_id] = {row: summary_of([c[row] for c in mine if c.get(row) is not None]) for row in rows}
        means[env_id]["seeds"] = [c["seed"] for c in mine]
        means[env_id]["zoo published"] = ZOO_PUBLISHED.get(env_id)
    # the evaluation (the mean action) is not set against training returns
    trained = tuple(row for row in rows if row != "zoo alone, eval")
    return {"cells": cells, "means": means, "against CleanRL": against_cleanrl(means, trained),
            "default chosen leave-one-env-out": loeo_default_choice(means),
            "paired": {base: paired_ratios(cells, trained, base) for base in PAIRED_BASES}}


def ratio_to_cleanrl(value: float, cleanrl: float) -> float:
    """How many times CleanRL's default alone a mean return is; where returns are negative
    (Reacher, Pusher: a cost) the ratio is taken the other way up, so above 1 is better."""
    return value / cleanrl if cleanrl > 0 else cleanrl / value


# the runs each row is set against cell by cell (same env, same seed)
PAIRED_BASES = ("CleanRL default alone", ONE_POLICY)


def paired_ratios(cells: list[dict], rows: tuple, base: str, resamples: int = 10_000) -> dict:
    """Per row: the geometric mean over the cells run in both of the row's ratio to `base`
    (ratio_to_cleanrl's convention), its 95% bootstrap interval over the cells, and on how many
    cells the row is ahead."""
    rng = np.random.default_rng(0)
    summary = {}
    for row in rows:
        if row == base:
            continue
        ratios = [ratio_to_cleanrl(c[row], c[base]) for c in cells if c.get(row) is not None and c.get(base) is not None]
        logs = np.log([r for r in ratios if r > 0])
        if len(logs) == 0:
            continue
        boot = logs[rng.integers(0, len(logs), size=(resamples, len(logs)))].mean(axis=1)
        summary[row] = {"geometric_mean": float(np.exp(logs.mean())),
                        "interval": [float(np.exp(np.percentile(boot, 2.5))), float(np.exp(np.percentile(boot, 97.5)))],
                        "cells": len(logs), "ahead": int((logs > 0).sum())}
    return summary


def against_cleanrl(means: dict, rows: tuple) -> dict:
    """Per row: the geometric mean over the envs of its mean return's ratio to CleanRL's default
    alone on the same env, the envs it covers, and on how many it is at least CleanRL's."""
    summary = {}
    for row in rows:
        if row == "CleanRL default alone":
            continue
        ratios = {env: ratio_to_cleanrl(m[row]["mean"], m["CleanRL default alone"]["mean"])
                  for env, m in means.items() if m.get(row) and m.get("CleanRL default alone")}
        if ratios and all(r > 0 for r in ratios.values()):
            summary[row] = {"geometric_mean": float(np.exp(np.mean(np.log(list(ratios.values()))))),
                            "envs": sorted(ratios), "at_least_cleanrl": sum(r >= 1 for r in ratios.values())}
    return summary


def loeo_default_choice(means: dict) -> dict | None:
    """Which of the three rules on one policy and its variants (DEFAULT_VARIANTS) a user would take for each
    env, judged on the other envs only: the one whose geometric mean over them of the mean return
    over CleanRL's default alone's is the highest. Only rows with every env scored take part; None
    when fewer than two do. The chosen rows' own returns make a row of their own, scored as the others."""
    family = [ONE_POLICY, *(SELECTION_ROWS[v] for v in DEFAULT_VARIANTS)]
    envs = list(means)
    complete = [row for row in family if all(means[e].get(row) and means[e].get("CleanRL default alone") for e in envs)]
    if len(complete) < 2 or len(envs) < 2:
        return None
    log_ratio = {row: {e: math.log(ratio_to_cleanrl(means[e][row]["mean"], means[e]["CleanRL default alone"]["mean"]))
                       for e in envs} for row in complete}
    chosen = {e: max(complete, key=lambda row: sum(log_ratio[row][o] for o in envs if o != e)) for e in envs}
    kept = [log_ratio[chosen[e]][e] for e in envs]
    return {"candidates": complete, "chosen": chosen, "geometric_mean": float(np.exp(np.mean(kept))),
            "at_least_cleanrl": sum(k >= 0 for k in kept)}


def summary_of(values: list[float]) -> dict | None:
    if not values:
        return None
    spread = float(np.std(values, ddof=1)) / math.sqrt(len(values)) if len(values) > 1 else None
    return {"mean": float(np.mean(values)), "stderr": spread, "n": len(values)}


def markdown(result: dict) -> str:
    def show(entry):
        if entry is None:
            return "–"
        text = f"{entry['mean']:,.0f}" if abs(entry["mean"]) >= 100 else f"{entry['mean']:.1f}"
        return text if entry["stderr"] is None else f"{text} ± {entry['stderr']:,.0f}" if abs(entry["mean"]) >= 100 \
            else f"{text} ± {entry['stderr']:.1f}"

    def show_with_seeds(entry, seeds: int) -> str:
        return show(entry) if entry is None or entry["n"] == seeds else f"{show(entry)} ({entry['n']} seed{'s' * (entry['n'] > 1)})"

    # two tables: the published configs and selection among them, beside the default command; the
    # single runs and the one-policy variants
    variants = [SELECTION_ROWS[v] for v in DEFAULT_VARIANTS]
    selection = [row for row in SELECTION_ROWS.values() if row not in variants]
    variants = [row for row in variants if any(m[row] for m in result["means"].values())]  # the ones run
    lines = ["| env (seeds) | zoo config alone | its evaluation (mean action) | rl-zoo3 published | "
             "CleanRL's default alone | the default command | " + " | ".join(selection) + " |",
             "|---|---:|---:|---:|---:|---:|" + "---:|" * len(selection)]
    for env_id, m in result["means"].items():
        published = m["zoo published"]
        lines.append(f"| {env_id} ({', '.join(map(str, m['seeds']))}) | {show(m['zoo alone'])} | "
                     f"{show(m['zoo alone, eval'])} | "
                     f"{'–' if published is None else f'{published[0]:,.0f} ± {published[1]:,.0f}'} | "
                     f"{show(m['CleanRL default alone'])} | {show_with_seeds(m[DEFAULT_ROW], len(m['seeds']))} | "
                     + " | ".join(show_with_seeds(m[row], len(m["seeds"])) for row in selection) + " |")
    lines += ["", "| env (seeds) | CleanRL's default alone | " + " | ".join(SINGLE_RUNS) + f" | {ONE_POLICY} | "
              + " | ".join(row.removeprefix("one policy, ") for row in variants) + " |",
              "|---|---:|" + "---:|" * (len(SINGLE_RUNS) + 1 + len(variants))]
    for env_id, m in result["means"].items():
        lines.append(f"| {env_id} ({', '.join(map(str, m['seeds']))}) | {show(m['CleanRL default alone'])} | "
                     + " | ".join(show(m[row]) for row in SINGLE_RUNS) + f" | {show(m[ONE_POLICY])} | "
                     + " | ".join(show_with_seeds(m[row], len(m["seeds"])) for row in variants) + " |")
    lines.append("")
    for row, entry in result["against CleanRL"].items():
        lines.append(f"- {row}: {entry['geometric_mean']:.2f}x CleanRL's default alone (geometric mean over "
                     f"{len(entry['envs'])} envs), at least CleanRL's on {entry['at_least_cleanrl']} of them")
    choice = result.get("default chosen leave-one-env-out")
    if choice:
        picks = ", ".join(f"{env}: {row}" for env, row in choice["chosen"].items())
        lines.append(f"- the one-policy variant chosen leave-one-env-out (among {len(choice['candidates'])} "
                     f"with every env run; {picks}): {choice['geometric_mean']:.2f}x CleanRL's default alone, at "
                     f"least CleanRL's on {choice['at_least_cleanrl']} of {len(choice['chosen'])}")
    for base, entries in result["paired"].items():
        lines.append("")
        lines.append(f"Cell by cell against {base} (geometric mean of the ratio, 95% bootstrap interval):")
        for row, entry in entries.items():
            low, high = entry["interval"]
            lines.append(f"- {row}: {entry['geometric_mean']:.2f}x [{low:.2f}, {high:.2f}], ahead on {entry['ahead']} "
                         f"of {entry['cells']} cells")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv)
    held_out = [e for e in args.envs if e.lower().startswith(grid.HELD_OUT)]
    if held_out:
        sys.exit(f"error: {held_out[0]} is held out for verification (Walker2d, Ant): it is never benchmarked or tuned on")
    unknown_envs = [e for e in args.envs if e not in grid.BROAD_ENVS]
    if unknown_envs:
        sys.exit(f"error: {unknown_envs[0]} is not a benchmark env; valid: {', '.join(grid.BROAD_ENVS)}")
    missing = [e for e in args.envs if preset(e) is None]
    if missing and args.runs and "own" in args.setups:
        sys.exit(f"error: {missing[0]} has no zoo preset, so --setups own cannot run on it (the selection set-ups "
                 f"can); envs with one: {', '.join(zoo_envs())}")
    unknown = [s for s in args.setups if s not in SETUPS]
    if unknown:
        sys.exit(f"error: unknown set-up {unknown[0]!r}; valid: {', '.join(SETUPS)}")
    if args.runs:
        jobs = [run_job(args, env_id, seed, setup) for setup in args.setups for seed in args.seeds
                for env_id in args.envs if not os.path.exists(trace_file(args, env_id, seed, setup))]
        grid.run_jobs(jobs, args.jobs)
    result = score(args)
    if not result["cells"]:
        sys.exit("error: no traced cell to score yet; make the runs with --runs")
    with open(args.out, "w") as f:
        json.dump({"args": vars(args), **result}, f, indent=1)
    print(markdown(result))


if __name__ == "__main__":
    main()
