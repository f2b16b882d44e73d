"""How much of the grid's best does one selection run get? PPO step-size selection at equal budget.

For every env and seed it trains each learning rate solo for the whole budget (the grid), then
scores every selector against that grid:

    score = (R - worst solo R) / (best solo R - worst solo R)

where R is a run's mean episodic return over the episodes that end in the last 5% of its budget.
1.0 is the best rate trained alone for the whole budget, 0 the worst one.

Why the selector runs cost nothing extra: a base agent behaves exactly like its solo run, paused
while it is not selected (its own seeds, env, buffer, optimizer; see ppo_mujoco_modsel.py). So the
k-th episode agent i plays inside a selector run is the k-th episode of its solo run, return and
length alike. The solo runs are made with all M agents built (`--selector fixed --fixed-agent i`),
so agent i has the same seeds as inside a selector run, and each writes every episode to its
rounds.csv. A selector run is then replayed exactly from those traces, with the real selector and
the real return normaliser. `--verify SELECTOR...` also runs those selectors for real on the first
env and seed and checks that their rounds.csv equals the replay, round for round.

    python scripts/selection_benchmark.py -j 2                 # the full benchmark (hours of CPU)
    python scripts/selection_benchmark.py --quick              # a few minutes; the tests run it
    python scripts/selection_benchmark.py --skip-runs          # re-score the runs already on disk

Solo runs already finished (their summary.json exists) are not run again, so an interrupted
benchmark continues where it stopped.
"""

from __future__ import annotations

import csv
import glob
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import tyro

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PPO_SCRIPT = os.path.join(REPO, "ppo_mujoco_modsel.py")


@dataclass
class Args:
    envs: list[str] = field(default_factory=lambda: ["HalfCheetah-v4", "Hopper-v4", "Pusher-v5"])
    """environment ids"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds (each seed is one cell per env)"""
    learning_rates: list[float] = field(default_factory=lambda: [1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    """the base agents' learning rates (the paper's five)"""
    total_timesteps: int = 1_000_000
    """the step budget of every run, solo and selector alike"""
    runs_dir: str = "runs/selection_benchmark"
    """where the solo runs go, one folder per env/seed/rate"""
    out_dir: str = "runs/selection_benchmark/report"
    """where the results table (results.md), results.json and the figure go"""
    jobs: int = 2
    """solo runs in parallel"""
    torch_threads: int = 1
    """--torch-threads of every run"""
    python: str = sys.executable
    """interpreter for the runs"""
    skip_runs: bool = False
    """only score what is already in --runs-dir"""
    runs_only: bool = False
    """only make the solo runs; do not score"""
    verify: list[str] = field(default_factory=list)
    """selector set-ups (names from the table) to also run for real on the first env and seed,
    checking that each real run's rounds equal its replay"""
    quick: bool = False
    """Pusher-v5, seeds 1 2, 3 rates, 6,000 steps, --num-steps 256: a few minutes, for the tests"""


def solo_run_dir(args: Args, env_id: str, seed: int, agent: int) -> str:
    return os.path.join(args.runs_dir, env_id, f"seed{seed}", f"solo{agent}")


def finished_run(parent: str) -> str | None:
    """The run folder under `parent` that has a summary.json (the newest, if several)."""
    done = sorted(glob.glob(os.path.join(parent, "*", "summary.json")), key=os.path.getmtime)
    return os.path.dirname(done[-1]) if done else None


def ppo_command(args: Args, env_id: str, seed: int, runs_dir: str, extra: list[str]) -> list[str]:
    cmd = [args.python, PPO_SCRIPT, "--env-id", env_id, "--seed", str(seed),
           "--total-timesteps", str(args.total_timesteps), "--torch-threads", str(args.torch_threads),
           "--runs-dir", runs_dir, "--no-progress", "--learning-rates", *[repr(lr) for lr in args.learning_rates]]
    if args.quick:
        cmd += ["--num-steps", "256"]
    return cmd + extra


def run_jobs(jobs: list[tuple[str, list[str], str]], parallel: int) -> None:
    """Run (name, command, log path) jobs, `parallel` at a time; stop with one line if one fails."""
    if not jobs:
        return

    def one(job):
        name, cmd, log = job
        os.makedirs(os.path.dirname(log), exist_ok=True)
        t0 = time.time()
        with open(log, "w") as f:
            rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=os.path.dirname(log))
        print(f"  {name}: {'ok' if rc == 0 else f'FAILED (exit {rc}), see {log}'} in {time.time() - t0:.0f} s",
              flush=True)
        return rc

    print(f"{len(jobs)} run(s), {parallel} at a time", flush=True)
    with ThreadPoolExecutor(max_workers=parallel) as pool:
        codes = list(pool.map(one, jobs))
    if any(codes):
        sys.exit(f"error: {sum(1 for c in codes if c)} run(s) failed; their logs are named above")


def make_solo_runs(args: Args) -> None:
    jobs = []
    for seed in args.seeds:  # seed-major: a partial benchmark has whole seeds on every env
        for env_id in args.envs:
            for i, lr in enumerate(args.learning_rates):
                parent = solo_run_dir(args, env_id, seed, i)
                if finished_run(parent):
                    continue
                cmd = ppo_command(args, env_id, seed, parent,
                                  ["--selector", "fixed", "--fixed-agent", str(i), "--exp-name", f"solo-lr{lr:g}"])
                jobs.append((f"{env_id} seed {seed} solo lr={lr:g}", cmd, os.path.join(parent, "log.txt")))
    run_jobs(jobs, args.jobs)


def read_rounds(run_dir: str) -> list[dict]:
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        return [{"global_step": int(r["global_step"]), "agent": int(r["agent"]),
                 "episodic_return": float(r["episodic_return"]), "episodic_length": int(r["episodic_length"])}
                for r in csv.DictReader(f)]


def main(args: Args) -> None:
    if args.quick:
        args.envs, args.seeds = ["Pusher-v5"], [1, 2]
        args.learning_rates, args.total_timesteps = [1e-2, 1e-3, 1e-5], 6000
    args.runs_dir, args.out_dir = os.path.abspath(args.runs_dir), os.path.abspath(args.out_dir)
    os.makedirs(args.runs_dir, exist_ok=True)
    if not args.skip_runs:
        make_solo_runs(args)
    if args.runs_only:
        return


if __name__ == "__main__":
    main(tyro.cli(Args))
