"""What sharing data between base agents buys: real runs with and without it, at equal budget.

Runs with sharing cannot be replayed from solo traces (an agent's episodes now depend on the
others'), so every set-up here is a real run. Runs already finished (summary.json exists) are
not run again, and one stopped part-way resumes from its checkpoint; the table is written after
every run, so a partial benchmark is readable.

PPO (--algo ppo): the default selector with and without --share-rollouts, scored as
scripts/selection_benchmark.py scores (1.0 = the best rate trained alone, 0 = the worst), against
the same solo grid (its traces in benchmark_traces/, made by selection_benchmark.py). The run
without sharing is replayed from those traces (exact); the run with sharing is real. Also each
agent's own return inside the shared run (its last 10 episodes) beside its solo run's final one.

    python scripts/sharing_benchmark.py --algo ppo --envs HalfCheetah-v4 Hopper-v4 --seeds 1 2 3

DQN (--algo dqn): independent agents (--no-share-replay), --share-replay with --train-agents acting and all,
and each architecture alone, all real runs: the last 10 / 50 games, the last 10 over the best
architecture's solo last 10 on the same game and seed (1.0 or more: as good as the best alone;
with a 95% bootstrap interval, each run's games resampled, and the same ratio over 50 games), the recommended
agent's evaluation (10 games, ε = 0.05), the replay memory (what it holds, transitions × bytes
each, and what it allocated, in whole chunks) and the SPS.

    python scripts/sharing_benchmark.py --algo dqn --envs BreakoutNoFrameskip-v4 --seeds 1 2
"""

from __future__ import annotations

import csv
import json
import os
import sys
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import tyro

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import selection_benchmark as grid  # noqa: E402
import env_setup  # noqa: E402
from command_line import exit_on_error  # noqa: E402


@dataclass
class Args:
    algo: str = "ppo"
    """ppo (--share-rollouts, scored against the solo grid) or dqn (--share-replay)"""
    envs: list[str] = field(default_factory=lambda: ["HalfCheetah-v4", "Hopper-v4"])
    """environment ids (Walker2d and Ant are held out and refused)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds"""
    total_timesteps: Optional[int] = None
    """the budget of every run (default: PPO 1,000,000, the solo grid's; DQN 200,000, the Breakout
    set-up of docs/results.md)"""
    dqn_flags: list[str] = field(default_factory=lambda: ["--learning-starts", "10000", "--buffer-size", "100000"])
    """flags every DQN run gets (the 200k-step Breakout set-up of docs/results.md); quoted groups are split at spaces"""
    runs_dir: str = "runs/sharing_benchmark"
    """where the runs go"""
    traces_dir: str = os.path.join(REPO, "benchmark_traces")
    """the solo grid's traces (PPO)"""
    reference: list[str] = field(default_factory=lambda: [os.path.join(REPO, "docs", "step_size_benchmark.json")])
    """selection_benchmark.py results.json files that give a cell's solo finals and its default run's
    score where the traces are not here (PPO)"""
    out_dir: str = "runs/sharing_benchmark/report"
    """where results.md, results.json and own_curves.png (PPO) or run_curves.png (DQN) go"""
    jobs: int = 1
    """runs in parallel"""
    torch_threads: int = 1
    """--torch-threads of every run"""
    python: str = sys.executable
    """interpreter for the runs"""
    skip_runs: bool = False
    """only score what is already in --runs-dir"""
    setups: Optional[list[str]] = None
    """the set-ups to run, by name (default: all of --algo's). PPO: 'default + --share-rollouts, dual clip',
    'default + --share-rollouts, behaviour', 'default + --share-rollouts, decoupled', 'default +
    --share-rollouts, decoupled, 1 epoch'. DQN: 'independent (--no-share-replay)', 'default + --share-replay,
    acting', 'default + --share-replay, all', 'default + --share-replay, all, safe', 'nature alone', 'shallow
    alone', 'tiny alone'"""
    earlier: list[str] = field(default_factory=list)
    """DQN: results.json files this script wrote before; their cells of --envs and --seeds stand in for
    the runs --runs-dir lacks, so that set-ups run at different times are scored together (their
    curves are not drawn: the files keep only each run's last 50 games)"""


# --total-timesteps when not given: the solo grid's budget (PPO) and the Breakout set-up of docs/results.md (DQN).
DEFAULT_BUDGET = {"ppo": 1_000_000, "dqn": 200_000}
# Each names its correction, the default (dual clip) included, so that a table says what it measured.
PPO_SETUPS = {"default + --share-rollouts, dual clip": ["--share-rollouts", "--share-correction", "dual_clip"],
              "default + --share-rollouts, behaviour": ["--share-rollouts", "--share-correction", "behaviour"],
              "default + --share-rollouts, decoupled": ["--share-rollouts", "--share-correction", "decoupled"],
              "default + --share-rollouts, decoupled, 1 epoch": ["--share-rollouts", "--share-correction", "decoupled",
                                                                 "--share-epochs", "1"]}
DQN_SETUPS = {
    "independent (--no-share-replay)": ["--no-share-replay"],
    "default + --share-replay, acting": ["--share-replay", "--train-agents", "acting"],
    "default + --share-replay, all": ["--share-replay", "--train-agents", "all"],
    # safe selection around nature (agent 1 of shallow, nature, tiny): kept unless another is
    # ahead with confidence
    "default + --share-replay, all, safe": ["--share-replay", "--train-agents", "all", "--selector-incumbent", "1"],
    "nature alone": ["--selector", "fixed", "--architectures", "nature"],
    "shallow alone": ["--selector", "fixed", "--architectures", "shallow"],
    "tiny alone": ["--selector", "fixed", "--architectures", "tiny"],
}
ALL_LEARN_SETUP = "default + --share-replay, all"  # every agent learns from one memory: as good as the best alone?


def run_dir(args: Args, env_id: str, seed: int, name: str) -> str:
    slug = name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "").replace("--", "")
    return os.path.join(args.runs_dir, env_id, f"seed{seed}", slug)


def command(args: Args, env_id: str, seed: int, flags: list[str], parent: str) -> list[str]:
    script = "ppo_mujoco_modsel.py" if args.algo == "ppo" else "dqn_atari_modsel.py"
    cmd = [args.python, os.path.join(REPO, script), "--env-id", env_id, "--seed", str(seed), "--total-timesteps",
           str(args.total_timesteps), "--torch-threads", str(args.torch_threads), "--runs-dir", parent, "--no-progress"]
    if args.algo == "ppo":  # rollouts shared between the paper's independent agents
        cmd += ["--no-shared-policy", "--learning-rates", *[repr(lr) for lr in grid.Args().learning_rates]]
    else:
        cmd += [*(word for flags in args.dqn_flags for word in flags.split()), "--save-model", "--eval-episodes", "10"]
    return cmd + flags


def read_rounds(path: str) -> list[dict]:
    with open(os.path.join(path, "rounds.csv")) as f:
        return [{"global_step": int(r["global_step"]), "agent": int(r["agent"]),
                 "episodic_return": float(r["episodic_return"]), "episodic_length": int(r["episodic_length"])}
                for r in csv.DictReader(f)]


def ppo_cell(args: Args, env_id: str, seed: int, name: str, path: str) -> dict | None:
    grid_args = grid.Args(total_timesteps=args.total_timesteps, traces_dir=args.traces_dir)
    labels = grid.agent_labels(grid_args)
    traces = [grid.solo_trace(grid_args, env_id, seed, i) if grid.has_trace(grid_args, env_id, seed, i) else None
              for i in range(len(labels))]
    if all(traces):
        solo = [grid.final_return(t, args.total_timesteps) for t in traces]
        rounds, _, _ = grid.replay([], traces, env_id, seed, grid_args)
        unshared = grid.final_return(rounds, args.total_timesteps)
    else:  # the grid scored earlier, on traces not kept here
        cells = [c for path in args.reference for c in json.load(open(path))["cells"]
                 if c["env"] == env_id and c["seed"] == seed]
        if not cells:
            return None  # the solo grid of this cell is not there yet
        solo, unshared = cells[0]["solo_final"], cells[0]["runs"]["default"]["final_return"]
    best, worst = max(solo), min(solo)
    span = best - worst if best > worst else 1.0
    with open(os.path.join(path, "summary.json")) as f:
        summary = json.load(f)
    shared_rounds = read_rounds(path)
    final = grid.final_return(shared_rounds, args.total_timesteps)
    own = []
    for i in range(len(labels)):
        mine = [r for r in shared_rounds if r["agent"] == i]
        own.append({"last10": float(np.mean([r["episodic_return"] for r in mine[-10:]])) if mine else None,
                    "last_step": mine[-1]["global_step"] if mine else None, "episodes": len(mine),
                    "steps": summary["agents"][i]["steps"]})
    return {"env": env_id, "seed": seed, "setup": name, "solo_final": solo, "labels": labels,
            "score": (final - worst) / span, "final_return": final, "unshared_score": (unshared - worst) / span,
            "unshared_final_return": unshared, "recommended": summary["recommended_agent"], "sps": summary["sps"],
            "own": own, "retired": [r["agent"] for r in summary["retired"]]}


def dqn_cell(args: Args, env_id: str, seed: int, name: str, path: str) -> dict:
    with open(os.path.join(path, "summary.json")) as f:
        summary = json.load(f)
    returns = [r["episodic_return"] for r in read_rounds(path)]
    return {"env": env_id, "seed": seed, "setup": name, "last10": float(np.mean(returns[-10:])),
            "last50": float(np.mean(returns[-50:])), "games": len(returns), "last_games": returns[-50:],
            "eval_mean": summary.get("eval", {}).get("mean"), "eval_std": summary.get("eval", {}).get("std"),
            "recommended": summary["recommended_label"], "replay_bytes": sum(summary["replay_bytes"]),
            "replay_held_bytes": sum(summary["replay_transitions"]) * summary["bytes_per_transition"],
            "replay_memories": summary["replay_memories"], "sps": summary["sps"],
            "updates": summary["agent_updates"]}


def read_earlier_cells(args: Args) -> list[dict]:
    """DQN: the cells of --earlier's files on --envs and --seeds, without what against_best_solo
    derives from the other cells (it is derived again with the cells there are now), or a
    one-line exit that names a file that is missing or is not a DQN results.json of this script."""
    cells = []
    for path in args.earlier:
        found = grid.read_results(path, "--earlier", "sharing_benchmark.py")
        wanted = {"env", "seed", "setup", "last10", "last_games"}
        if (not isinstance(found["args"], dict) or found["args"].get("algo") != "dqn" or not isinstance(found["cells"], list)
                or not all(isinstance(cell, dict) and wanted <= set(cell) for cell in found["cells"])):
            sys.exit(f"error: --earlier {path} is not a DQN results.json of scripts/sharing_benchmark.py")
        for cell in found["cells"]:
            if cell["env"] in args.envs and cell["seed"] in args.seeds:
                cells.append({k: v for k, v in cell.items() if not k.startswith(("best_solo", "vs_best_solo"))})
    return cells


def with_earlier_cells(cells: list[dict], earlier: list[dict]) -> list[dict]:
    """`cells` and each earlier cell whose (env, seed, set-up) is not among them, in the order of
    env, seed and DQN_SETUPS (set-ups this script no longer has last)."""
    have = {(c["env"], c["seed"], c["setup"]) for c in cells}
    merged = cells + [c for c in earlier if (c["env"], c["seed"], c["setup"]) not in have]
    order = list(DQN_SETUPS)
    envs = list(dict.fromkeys(c["env"] for c in merged))
    return sorted(merged, key=lambda c: (envs.index(c["env"]), c["seed"],
                                         order.index(c["setup"]) if c["setup"] in order else len(order)))


def ratio_interval(games: list[float], solo_games: list[float], reps: int = 2000) -> list[float] | None:
    """95% bootstrap interval of mean(games) / mean(solo_games), the games of each run resampled
    apart (the two runs are independent); None where the solo's resampled mean can be 0."""
    rng = np.random.default_rng(0)
    ours = rng.choice(games, size=(reps, len(games))).mean(axis=1)
    theirs = rng.choice(solo_games, size=(reps, len(solo_games))).mean(axis=1)
    if np.any(theirs <= 0):
        return None
    return [float(q) for q in np.percentile(ours / theirs, [2.5, 97.5])]


def against_best_solo(cells: list[dict]) -> None:
    """DQN: each cell's last-10 score over the best architecture's solo last-10 on the same game and
    seed (`vs_best_solo`; 1.0 or more: as good as the best alone), None until a solo run there is finished.
    Where the cells carry their games, also its 95% bootstrap interval (`vs_best_solo_ci`) and the
    same ratio over the last 50 games against the same solo run (`vs_best_solo_50`), which is less
    noisy than 10 games."""
    for cell in cells:
        solo = [c for c in cells if (c["env"], c["seed"]) == (cell["env"], cell["seed"]) and c["setup"].endswith(" alone")]
        best = max(solo, key=lambda c: c["last10"], default=None)
        cell["best_solo_last10"] = best["last10"] if best else None
        scored = best is not None and best["last10"] > 0
        cell["vs_best_solo"] = cell["last10"] / best["last10"] if scored else None
        cell["vs_best_solo_ci"] = cell["vs_best_solo_50"] = None
        if scored and "last_games" in cell and "last_games" in best:
            cell["vs_best_solo_50"] = cell["last50"] / best["last50"] if best["last50"] > 0 else None
            if cell is not best:
                cell["vs_best_solo_ci"] = ratio_interval(cell["last_games"][-10:], best["last_games"][-10:])


def trailing_mean(returns: np.ndarray, window: int = 10) -> np.ndarray:
    """Each episode's mean return over it and the `window` - 1 before it (fewer at the start)."""
    return np.convolve(returns, np.ones(window))[: len(returns)] / np.minimum(np.arange(1, len(returns) + 1), window)


def own_curve(episodes: list[tuple[int, float]], window: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(own steps at each episode's end, mean return of the last `window` episodes) of one agent."""
    lengths, returns = np.array([n for n, _ in episodes]), np.array([r for _, r in episodes])
    return np.cumsum(lengths), trailing_mean(returns, window)


def draw_panels(runs: list[tuple[str, int, str, str]], columns: int, size: tuple[float, float], xlabel: str,
                ylabel: str, path: str, draw) -> None:
    """One panel per (env, seed) of `runs`, `columns` to a row, filled by draw(ax, env_id, seed); nothing
    is written when there are no runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = list(dict.fromkeys((env_id, seed) for env_id, seed, _, _ in runs))
    if not cells:
        return
    columns = min(columns, len(cells))
    rows = -(-len(cells) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(size[0] * columns, size[1] * rows), squeeze=False)
    for ax in axes.ravel()[len(cells):]:
        ax.set_visible(False)
    for ax, (env_id, seed) in zip(axes.ravel(), cells):
        draw(ax, env_id, seed)
        ax.set_title(f"{env_id} seed {seed}", fontsize=10)
        ax.set_xlabel(xlabel)
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1e3:.0f}k")
        ax.legend(fontsize=6)
    for row in axes:
        row[0].set_ylabel(ylabel)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_run_curves(runs: list[tuple[str, int, str, str]], path: str) -> None:
    """DQN: one panel per game and seed, each finished run's score (mean of its last 10 games,
    whichever agent played them) against the run's steps; the architectures alone dashed."""
    names = list(dict.fromkeys(name for _, _, name, _ in runs))

    def draw(ax, env_id: str, seed: int) -> None:
        for env, s, name, run in runs:
            if (env, s) == (env_id, seed):
                rounds = read_rounds(run)
                alone = name.endswith(" alone")
                ax.plot([r["global_step"] for r in rounds], trailing_mean(np.array([r["episodic_return"] for r in rounds])),
                        color=f"C{names.index(name)}", lw=1.0 if alone else 1.4, ls="--" if alone else "-", label=name)

    draw_panels(runs, 2, (5.6, 3.8), "the run's steps", "game score (mean of the last 10)", path, draw)


def plot_own_curves(args: Args, runs: list[tuple[str, int, str, str]], path: str) -> None:
    """One panel per env and seed: each agent that played 100k or more of its own steps in a shared
    run, its return against its own steps in each shared run (solid) beside its solo run (dashed)."""
    grid_args = grid.Args(total_timesteps=args.total_timesteps, traces_dir=args.traces_dir)
    labels = grid.agent_labels(grid_args)

    def draw(ax, env_id: str, seed: int) -> None:
        solo_drawn = set()
        for k, (name, run) in enumerate((name, run) for e, s, name, run in runs if (e, s) == (env_id, seed)):
            rounds = read_rounds(run)
            for i, label in enumerate(labels):
                mine = [(r["episodic_length"], r["episodic_return"]) for r in rounds if r["agent"] == i]
                if sum(n for n, _ in mine) < 100_000:
                    continue
                ax.plot(*own_curve(mine), color=f"C{i}", lw=1.2, ls=["-", "-.", ":"][k % 3], label=f"{label}, {name}")
                if i not in solo_drawn and grid.has_trace(grid_args, env_id, seed, i):
                    solo_drawn.add(i)
                    solo = grid.solo_trace(grid_args, env_id, seed, i)
                    ax.plot(*own_curve([(t["episodic_length"], t["episodic_return"]) for t in solo]), color=f"C{i}",
                            lw=1.0, ls="--", alpha=0.7, label=f"{label}, solo")

    draw_panels(runs, 3, (4.6, 3.6), "the agent's own steps", "episodic return (mean of 10)", path, draw)


def summarise(cells: list[dict], reps: int = 2000) -> dict[str, dict]:
    """Per PPO set-up: the IQM of its scores and of the default's on the same cells, and the mean
    per-cell difference (the runs are paired: same env, seed and solo grid), each with a 95%
    stratified bootstrap interval."""
    out = {}
    for name in dict.fromkeys(c["setup"] for c in cells):
        mine = [c for c in cells if c["setup"] == name]
        mean, ci, higher, count = grid.paired_difference(
            grid.by_env(mine, lambda c: c["score"] - c["unshared_score"]), reps)
        out[name] = {
            "cells": count,
            "iqm": grid.iqm([c["score"] for c in mine]),
            "iqm_ci": grid.bootstrap_interval(grid.by_env(mine, lambda c: c["score"]), grid.iqm, reps),
            "iqm_default": grid.iqm([c["unshared_score"] for c in mine]),
            "iqm_default_ci": grid.bootstrap_interval(grid.by_env(mine, lambda c: c["unshared_score"]), grid.iqm, reps),
            "mean_difference": mean,
            "mean_difference_ci": ci,
            "cells_higher": higher,
        }
    return out


def markdown(cells: list[dict], summary: dict[str, dict], args: Args) -> str:
    """The results table; for PPO, each set-up's `summarise` line after it."""
    if args.algo == "ppo":
        lines = ["| env | seed | set-up | score, default | score, with sharing | recommended | SPS (shared run) | "
                 "each agent in the shared run: last 10 episodes (own steps) / solo final |",
                 "|---|---:|---|---:|---:|---|---:|---|"]
        for c in cells:
            own = "; ".join(f"{label}: {o['last10']:.0f} ({o['steps'] / 1e3:.0f}k) / {s:.0f}" if o["last10"] is not None
                            else f"{label}: – / {s:.0f}" for label, o, s in zip(c["labels"], c["own"], c["solo_final"]))
            lines.append(f"| {c['env']} | {c['seed']} | {c['setup']} | {c['unshared_score']:.2f} | {c['score']:.2f} | "
                         f"{c['labels'][c['recommended']] if c['recommended'] is not None else '–'} | {c['sps']:.0f} | {own} |")
        for name, s in summary.items():
            lines += ["", f"{name}: IQM over {s['cells']} cell(s) {s['iqm']:.2f} [{s['iqm_ci'][0]:.2f}, "
                      f"{s['iqm_ci'][1]:.2f}], against {s['iqm_default']:.2f} [{s['iqm_default_ci'][0]:.2f}, "
                      f"{s['iqm_default_ci'][1]:.2f}] for the default on the same cells; mean difference "
                      f"{s['mean_difference']:+.2f} [{s['mean_difference_ci'][0]:+.2f}, {s['mean_difference_ci'][1]:+.2f}], "
                      f"higher on {s['cells_higher']} of {s['cells']} (95% bootstrap intervals, seeds resampled within "
                      "each env)"]
        return "\n".join(lines) + "\n"
    lines = ["| game | seed | set-up | last 10 / 50 games | last 10 over the best solo's [95%] | last 50 over its | games | "
             "recommended | eval (10 games) | replay memory: held / allocated | SPS | gradient steps |",
             "|---|---:|---|---:|---:|---:|---:|---|---:|---:|---:|---|"]
    for c in cells:
        ev = f"{c['eval_mean']:.1f} ± {c['eval_std']:.1f}" if c["eval_mean"] is not None else "–"
        ratio = f"{c['vs_best_solo']:.2f}" if c.get("vs_best_solo") is not None else "– (no solo run yet)"
        if c.get("vs_best_solo_ci") is not None:
            ratio += " [{:.2f}, {:.2f}]".format(*c["vs_best_solo_ci"])
        ratio_50 = f"{c['vs_best_solo_50']:.2f}" if c.get("vs_best_solo_50") is not None else "–"
        lines.append(f"| {c['env']} | {c['seed']} | {c['setup']} | {c['last10']:.1f} / {c['last50']:.1f} | {ratio} | {ratio_50} | {c['games']} | "
                     f"{c['recommended']} | {ev} | {c['replay_held_bytes'] / 2**20:.0f} / {c['replay_bytes'] / 2**20:.0f} MiB "
                     f"({c['replay_memories']}) | "
                     f"{c['sps']:.0f} | {', '.join(f'{u:,}' for u in c['updates'])} |")
    scored = [c for c in cells if c["setup"] == ALL_LEARN_SETUP and c.get("vs_best_solo") is not None]
    if scored:
        sure = [c for c in scored if c.get("vs_best_solo_ci") is not None and c["vs_best_solo_ci"][0] >= 1.0]
        lines += ["", f"{ALL_LEARN_SETUP} against the best architecture alone on the same game and seed: at or above 1.0 on "
                  f"{sum(c['vs_best_solo'] >= 1.0 for c in scored)} of {len(scored)} scored cell(s), with the 95% "
                  f"interval's lower end at or above 1.0 on {len(sure)}"]
    return "\n".join(lines) + "\n"


def main(args: Args) -> None:
    if args.algo not in ("ppo", "dqn"):
        sys.exit(f"error: unknown --algo {args.algo!r}; valid: ppo, dqn")
    held_out = [e for e in args.envs if e.lower().startswith(grid.HELD_OUT)]
    if held_out:
        sys.exit(f"error: {held_out[0]} is held out for verification (Walker2d, Ant): it is never benchmarked or tuned on")
    if args.total_timesteps is None:
        args.total_timesteps = DEFAULT_BUDGET[args.algo]
    args.runs_dir, args.out_dir = os.path.abspath(args.runs_dir), os.path.abspath(args.out_dir)
    args.traces_dir = os.path.abspath(args.traces_dir)
    setups = PPO_SETUPS if args.algo == "ppo" else DQN_SETUPS
    unknown = [name for name in args.setups or [] if name not in setups]
    if unknown:
        sys.exit(f"error: unknown --setups {unknown[0]!r} for --algo {args.algo}; valid: " + ", ".join(map(repr, setups)))
    if args.setups:
        setups = {name: setups[name] for name in args.setups}
    if args.earlier and args.algo != "dqn":
        sys.exit("error: --earlier takes DQN results.json files; with --algo ppo the grid's cells come from --traces-dir")
    earlier = read_earlier_cells(args)
    if not args.skip_runs:
        # the run script's own check (one line and exit status 2), so that a bad id stops here
        # rather than in every run it would start
        check_env = env_setup.check_mujoco_env if args.algo == "ppo" else env_setup.check_game_env
        with exit_on_error():
            for env_id in args.envs:
                check_env(env_id)
    todo = [(env_id, seed, name, flags) for seed in args.seeds for env_id in args.envs for name, flags in setups.items()]

    def report() -> None:
        cells, finished = [], []
        for env_id, seed, name, _ in todo:
            path = grid.finished_run(run_dir(args, env_id, seed, name))
            if path is not None:
                finished.append((env_id, seed, name, path))
                cell = ppo_cell(args, env_id, seed, name, path) if args.algo == "ppo" else dqn_cell(args, env_id, seed, name, path)
                if cell is not None:
                    cells.append(cell)
        os.makedirs(args.out_dir, exist_ok=True)
        if args.algo == "dqn":
            cells = with_earlier_cells(cells, earlier)
            against_best_solo(cells)
        summary = summarise(cells) if args.algo == "ppo" else {}
        with open(os.path.join(args.out_dir, "results.json"), "w") as f:
            json.dump({"cells": cells, "summary": summary, "args": vars(args)}, f, indent=1)
        with open(os.path.join(args.out_dir, "results.md"), "w") as f:
            f.write(markdown(cells, summary, args))
        if args.algo == "ppo":
            plot_own_curves(args, finished, os.path.join(args.out_dir, "own_curves.png"))
        else:
            plot_run_curves(finished, os.path.join(args.out_dir, "run_curves.png"))

    jobs = []
    for env_id, seed, name, flags in todo:
        parent = run_dir(args, env_id, seed, name)
        if args.skip_runs or grid.finished_run(parent):
            continue
        jobs.append((f"{env_id} seed {seed} {name}",
                     grid.start_or_resume(command(args, env_id, seed, flags, parent), parent, args.torch_threads),
                     os.path.join(parent, "log.txt"), report))
    grid.run_jobs(jobs, args.jobs)
    report()
    print(open(os.path.join(args.out_dir, "results.md")).read())
    print(f"results in {args.out_dir}", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args))
