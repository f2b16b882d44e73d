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

    python scripts/selection_benchmark.py --jobs 2             # the full benchmark (hours of CPU)
    python scripts/selection_benchmark.py --quick              # about a minute; the tests run it
    python scripts/selection_benchmark.py --skip-runs          # re-score the runs already on disk
    python scripts/selection_benchmark.py --status             # where the solo grid stands

Every finished solo run's episodes (return and length, exactly as its rounds.csv has them) are
copied into --traces-dir, by default benchmark_traces/ in the repository, which is committed: the
grid outlives the machine that ran it, and scoring needs only those traces. A solo run whose trace
or finished run folder exists is not run again, so an interrupted benchmark continues where it
stopped, on this machine or on a fresh clone. A run that was stopped part-way (killed, or its
machine taken away) is resumed from its last checkpoint (`--resume`), on the same machine.
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import gzip
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import tyro

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PPO_SCRIPT = os.path.join(REPO, "ppo_mujoco_modsel.py")


@dataclass
class Args:
    envs: list[str] = field(default_factory=lambda: list(BROAD_ENVS))
    """environment ids (Walker2d and Ant are held out for verification and refused)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds (each seed is one cell per env)"""
    task: str = "step_size"
    """which candidate set: step_size (the paper's five learning rates, --learning-rates),
    rollout_x_width (rollout length x network width, four --agents) or alternatives (CleanRL's
    default config and a KL-adaptive step size, each traced alone)"""
    learning_rates: list[float] = field(default_factory=lambda: [1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    """the base agents' learning rates (the paper's five), for --task step_size"""
    total_timesteps: int = 1_000_000
    """the step budget of every run, solo and selector alike"""
    runs_dir: str = "runs/selection_benchmark"
    """where the solo runs go, one folder per env/seed/agent (under a task folder for tasks other
    than step_size)"""
    traces_dir: str | None = None
    """where each finished solo run's episodes are kept for scoring (committed, so that the grid
    survives the machine); default: benchmark_traces/ in the repository, or RUNS_DIR/traces with
    --quick"""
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
    status: bool = False
    """only list where the solo grid stands: each run traced, finished, running, stopped part-way
    (at which step) or not started; runs and scores nothing"""
    verify: list[str] = field(default_factory=list)
    """selector set-ups (names from the table) to also run for real on the first env and seed,
    checking that each real run's rounds equal its replay"""
    setups: Optional[list[str]] = None
    """the selector set-ups to score, names from SETUPS (see --extra-setups); None: every set-up whose
    candidates this task has"""
    extra_setups: list[str] = field(default_factory=list)
    """more set-ups to score, each "NAME: FLAGS" with FLAGS the selector flags of ppo_mujoco_modsel.py,
    e.g. 'c0.25: --selector d3rb --selector-c 0.25'"""
    with_cells: list[str] = field(default_factory=list)
    """earlier results.json files whose cells are added where this benchmark has no traces for
    that env and seed (the runs are deterministic, so an earlier score of a cell is its score);
    they must hold every set-up being scored"""
    targets_with: list[str] = field(default_factory=list)
    """results.json files of the other --task: their cells join the two seed groups' IQMs of the
    comparison with the single runs and its pick, so that the default is chosen over both tasks; they must
    hold every set-up being scored"""
    bootstrap: int = 2000
    """bootstrap resamples for the intervals"""
    quick: bool = False
    """Pusher-v5, seeds 1 2, rates 1e-2 1e-3 1e-4 and the two alternatives, 3,000 steps, --num-steps 256:
    a few minutes, for the tests"""


# The broad benchmark: seven MuJoCo envs of different kinds (locomotion with and without early
# termination, a manipulator, a reacher, a balance task, a high-dimensional body). Walker2d and Ant
# are held out to check the result and never run here.
BROAD_ENVS = ("HalfCheetah-v4", "Hopper-v4", "Pusher-v5", "Swimmer-v4", "Reacher-v4", "InvertedDoublePendulum-v4",
              "Humanoid-v4")
HELD_OUT = ("walker2d", "ant")
# A second task of another kind, through --agents: rollout length x hidden width.
TASKS = {
    "step_size": None,
    "rollout_x_width": ["num_steps=512,hidden_size=64", "num_steps=512,hidden_size=256",
                        "num_steps=2048,hidden_size=64", "num_steps=2048,hidden_size=256"],
    # The single runs a user would make instead: CleanRL's default config (3e-4, annealed over the
    # agent's own steps) and rsl_rl's KL-adaptive step size (start 1e-3, desired KL 0.01).
    "alternatives": ["learning_rate=0.0003,anneal_lr=True", "learning_rate=0.001,desired_kl=0.01"],
}

# Each set-up is the selector flags of ppo_mujoco_modsel.py; "default" is the script's own defaults.
SETUPS = {
    "round_robin": ["--selector", "round_robin"],
    "successive_halving": ["--selector", "successive_halving"],
    "successive_halving (rounds)": ["--selector", "successive_halving", "--selector-schedule", "rounds"],
    "ucb": ["--selector", "ucb", "--selector-delta", "0.01"],
    "d3rb (paper)": ["--selector", "d3rb", "--selector-c", "1", "--selector-delta", "0.01", "--selector-d-min", "1",
                     "--return-normalization", "arrival"],
    "d3rb_budget (default until 2026-12-15)": ["--selector", "d3rb_budget"],
    "default": [],  # the script's default selector over the task's candidates
    "early stop": ["--selector-early-stop"],
    # The single runs a user would make instead, scored on the same scale as the candidates.
    "CleanRL default alone": ["--candidates", "cleanrl_default", "--selector", "fixed"],
    "KL-adaptive alone": ["--candidates", "kl_adaptive", "--selector", "fixed"],
    # The main command with no flags: its default candidates (CleanRL's default, KL-adaptive and lr
    # 1e-4) under the default selector; then the levers around it.
    "the default command": ["--candidates", "cleanrl_default,kl_adaptive,lr=0.0001"],
    "the default command, early stop": ["--candidates", "cleanrl_default,kl_adaptive,lr=0.0001",
                                        "--selector-early-stop"],
    "the default command, round robin": ["--candidates", "cleanrl_default,kl_adaptive,lr=0.0001", "--selector",
                                         "round_robin"],
    "the default command, safe": ["--candidates", "cleanrl_default,kl_adaptive,lr=0.0001", "--selector-incumbent",
                                  "0"],
    # eta 9 over three candidates: a first rung of a quarter of the budget instead of a half
    "the default command, eta 9": ["--candidates", "cleanrl_default,kl_adaptive,lr=0.0001", "--selector-eta", "9"],
    "all seven": ["--candidates", "lr=0.01,lr=0.001,lr=0.0001,lr=1e-05,lr=1e-06,cleanrl_default,kl_adaptive"],
}
# Solo runs beyond the task's own candidates that a set-up may select over (--candidates): the
# alternatives task's agents, traced at their index there, so that a set-up listing them first
# replays exactly what a real run with those --agents does.
POOL = {"cleanrl_default": ("alternatives", 0), "kl_adaptive": ("alternatives", 1)}
# CleanRL's published mean returns of ppo_continuous_action (its default config) at 1M steps.
CLEANRL_PUBLISHED = {"HalfCheetah-v4": 1443, "Hopper-v4": 2383, "Humanoid-v4": 716}
LAST_FRACTION = 0.05  # a run's final return: its episodes that end in the last 5% of the budget
# Seeds 1-3 choose a default and seeds 4-5, not looked at while choosing, confirm it.
CHOOSING_SEEDS = (1, 2, 3)
# What a default must meet: each env's mean score at least MIN_ENV_MEAN, at least MIN_CANDIDATES
# candidates (it still selects), and a mean raw return at least the better single run's on RAW_WINS
# of the seven envs.
MIN_ENV_MEAN, MIN_CANDIDATES, RAW_WINS = 0.6, 3, 5
ALONE = ("CleanRL default alone", "KL-adaptive alone")


def split_candidates(flags: list[str]) -> tuple[list[str] | None, list[str]]:
    """A set-up's `--candidates NAME,NAME` (the benchmark's own flag: which solo runs it selects
    over, names from agent_labels or POOL), and the rest, ppo_mujoco_modsel.py's flags."""
    if "--candidates" not in flags:
        return None, flags
    at = flags.index("--candidates")
    if at + 1 >= len(flags):
        sys.exit("error: --candidates takes NAME,NAME,... (solo runs of the task or of POOL)")
    return flags[at + 1].split(","), flags[:at] + flags[at + 2:]


def pool_names(args: Args) -> list[str]:
    """Every solo run a set-up may select over: the task's candidates, then POOL's."""
    return agent_labels(args) + ([] if args.task == "alternatives" else list(POOL))


def pool_source(args: Args, name: str) -> tuple[Args, int]:
    """(the args of the task that traced solo run `name`, its index there)."""
    if name in agent_labels(args):
        return args, agent_labels(args).index(name)
    if name in POOL and args.task != "alternatives":
        task, index = POOL[name]
        return dataclasses.replace(args, task=task), index
    sys.exit(f"error: unknown candidate {name!r}; valid: {', '.join(pool_names(args))}")


def agent_spec(args: Args, name: str) -> str:
    """The --agents entry that gives solo run `name`'s agent."""
    task_args, index = pool_source(args, name)
    if TASKS[task_args.task] is None:
        return f"learning_rate={task_args.learning_rates[index]!r}"
    return TASKS[task_args.task][index]


def setup_candidates(args: Args, flags: list[str]) -> list[str]:
    names, _ = split_candidates(flags)
    return agent_labels(args) if names is None else names


def agents_flags(args: Args, names: list[str]) -> list[str]:
    """The --agents flags that give these solo runs' agents, in this order."""
    return ["--agents", *[agent_spec(args, n) for n in names]]


def candidate_flags(args: Args) -> list[str]:
    """The flags that give every run the task's base agents."""
    if TASKS[args.task] is None:
        return ["--learning-rates", *[repr(lr) for lr in args.learning_rates]]
    return ["--agents", *TASKS[args.task]]


def agent_labels(args: Args) -> list[str]:
    if TASKS[args.task] is None:
        return [f"lr={lr:g}" for lr in args.learning_rates]
    return list(TASKS[args.task])


def solo_run_dir(args: Args, env_id: str, seed: int, agent: int) -> str:
    task_dir = args.runs_dir if args.task == "step_size" else os.path.join(args.runs_dir, args.task)
    return os.path.join(task_dir, env_id, f"seed{seed}", f"solo{agent}")


def finished_run(parent: str) -> str | None:
    """The run folder under `parent` that has a summary.json (the newest, if several)."""
    done = sorted(glob.glob(os.path.join(parent, "*", "summary.json")), key=os.path.getmtime)
    return os.path.dirname(done[-1]) if done else None


def stopped_run(parent: str) -> str | None:
    """The newest run folder under `parent` that has a checkpoint but no summary.json: a run that
    was stopped part-way and can go on with --resume."""
    from checkpoints import CHECKPOINT_NAME

    stopped = [os.path.dirname(ckpt) for ckpt in glob.glob(os.path.join(parent, "*", CHECKPOINT_NAME))
               if not os.path.exists(os.path.join(os.path.dirname(ckpt), "summary.json"))]
    return max(stopped, key=os.path.getmtime) if stopped else None


def start_or_resume(cmd: list[str], parent: str, torch_threads: int) -> list[str]:
    """`cmd` (python, script, flags...), or, where a run under `parent` was stopped part-way, the
    same script resuming it: --resume takes every other flag from the run's checkpoint."""
    stopped = stopped_run(parent)
    if stopped is None:
        return cmd
    return [cmd[0], cmd[1], "--resume", stopped, "--torch-threads", str(torch_threads), "--no-progress"]


def trace_path(args: Args, env_id: str, seed: int, agent: int) -> str:
    return os.path.join(args.traces_dir, args.task, env_id, f"seed{seed}", f"solo{agent}.csv.gz")


def trace_settings(args: Args) -> dict:
    """What a trace depends on beyond env, seed and agent; a trace made with other settings is refused."""
    return {"agents": agent_labels(args), "total_timesteps": args.total_timesteps,
            "extra_flags": ["--num-steps", "256"] if args.quick else []}


def save_trace(args: Args, env_id: str, seed: int, agent: int, run_dir: str) -> None:
    """Copy a finished solo run's episodes (the rounds.csv strings, so that scores stay exact) into
    the traces folder. The first line records the settings the run was made with, so that each
    file stands alone (several benchmark processes may write traces at once)."""
    path = trace_path(args, env_id, seed, agent)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        rows = [(r["episodic_return"], r["episodic_length"]) for r in csv.DictReader(f)]
    tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
    with gzip.open(tmp, "wt", compresslevel=9) as f:
        f.write("# " + json.dumps(trace_settings(args)) + "\n")
        f.write("episodic_return,episodic_length\n")
        f.writelines(f"{ret},{length}\n" for ret, length in rows)
    os.replace(tmp, path)


def trace_header(path: str) -> dict:
    with gzip.open(path, "rt") as f:
        first = f.readline()
    return json.loads(first[2:]) if first.startswith("# ") else {}


def has_trace(args: Args, env_id: str, seed: int, agent: int) -> bool:
    path = trace_path(args, env_id, seed, agent)
    if not os.path.exists(path):
        return False
    settings = trace_header(path)
    if settings != trace_settings(args):
        sys.exit(f"error: {path} was made with {settings}, not this benchmark's {trace_settings(args)}; "
                 f"use another --traces-dir")
    return True


def read_trace(path: str) -> list[dict]:
    """A solo run's episodes; its global step after an episode is the sum of the lengths so far."""
    with gzip.open(path, "rt") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    steps = np.cumsum([int(r["episodic_length"]) for r in rows])
    return [{"global_step": int(step), "agent": -1, "episodic_return": float(r["episodic_return"]),
             "episodic_length": int(r["episodic_length"])} for r, step in zip(rows, steps)]


def keep_run_trace(path: str, run_dir: str, figures: dict) -> None:
    """A finished run's whole rounds.csv (every round: agent, step, return, length), with
    `figures` from its summary on the first line, for a benchmark of real runs that cannot be
    replayed (their agents share data)."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        body = f.read()
    tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
    with gzip.open(tmp, "wt", compresslevel=9) as f:
        f.write("# " + json.dumps(figures) + "\n" + body)
    os.replace(tmp, path)


def read_run_trace(path: str) -> tuple[dict, list[dict]]:
    """(figures, rounds) of a trace `keep_run_trace` wrote."""
    with gzip.open(path, "rt") as f:
        figures = json.loads(f.readline()[2:])
        rounds = [{"global_step": int(r["global_step"]), "agent": int(r["agent"]),
                   "episodic_return": float(r["episodic_return"]), "episodic_length": int(r["episodic_length"])}
                  for r in csv.DictReader(f)]
    return figures, rounds


def solo_trace(args: Args, env_id: str, seed: int, agent: int) -> list[dict] | None:
    """Agent `agent`'s solo episodes in this cell: from the traces folder, or from a finished run
    folder (whose trace is then saved); None while neither exists."""
    if not has_trace(args, env_id, seed, agent):
        run_dir = finished_run(solo_run_dir(args, env_id, seed, agent))
        if run_dir is None:
            return None
        save_trace(args, env_id, seed, agent, run_dir)
    return read_trace(trace_path(args, env_id, seed, agent))


def ppo_command(args: Args, env_id: str, seed: int, runs_dir: str, extra: list[str]) -> list[str]:
    """The run these flags give; a set-up's --candidates become the --agents they name."""
    names, extra = split_candidates(extra)
    candidates = candidate_flags(args) if names is None else agents_flags(args, names)
    # Solo runs and the set-ups replayed from them are the paper's independent agents (Algorithm 2);
    # a set-up that names --shared-policy is run as it is.
    independent = [] if "--shared-policy" in extra else ["--no-shared-policy"]
    cmd = [args.python, PPO_SCRIPT, "--env-id", env_id, "--seed", str(seed),
           "--total-timesteps", str(args.total_timesteps), "--torch-threads", str(args.torch_threads),
           "--runs-dir", runs_dir, "--no-progress", *independent, *candidates]
    if args.quick:
        cmd += ["--num-steps", "256"]
    return cmd + extra


def busy_run(parent: str) -> bool:
    """Whether a run under `parent` looks alive: a run still going writes an episode to its
    rounds.csv every few seconds."""
    return any(time.time() - os.path.getmtime(path) < 300 for path in glob.glob(os.path.join(parent, "*", "rounds.csv")))


def print_status(args: Args) -> None:
    """The solo grid's state, one line per env and seed, then the totals."""
    from checkpoints import CHECKPOINT_NAME, read_meta

    labels = agent_labels(args)
    counts = {"traced": 0, "finished": 0, "running": 0, "stopped": 0, "not started": 0}
    complete = {"seeds 1-3": [0, 0], "seeds 4-5": [0, 0]}  # cells whose every solo run is traced, of all
    print(f"solo grid of --task {args.task} ({len(labels)} agents: {', '.join(labels)}), traces in {args.traces_dir}")
    for seed in args.seeds:
        for env_id in args.envs:
            states = []
            for i in range(len(labels)):
                parent = solo_run_dir(args, env_id, seed, i)
                if has_trace(args, env_id, seed, i):
                    state, shown = "traced", "traced"
                elif finished_run(parent):
                    state, shown = "finished", "finished"
                elif (stopped := stopped_run(parent)) is not None:
                    step = read_meta(os.path.join(stopped, CHECKPOINT_NAME))["global_step"]
                    state, shown = ("running", f"running, checkpoint at {step:,}") if busy_run(parent) else \
                        ("stopped", f"stopped at {step:,}")
                elif busy_run(parent):
                    state, shown = "running", "running, no checkpoint yet"
                else:
                    state, shown = "not started", "-"
                counts[state] += 1
                states.append(shown)
            print(f"  {env_id} seed {seed}: " + " | ".join(states))
            group = complete["seeds 1-3" if seed in CHOOSING_SEEDS else "seeds 4-5"]
            group[0] += all(shown == "traced" for shown in states)
            group[1] += 1
    total = sum(counts.values())
    print(f"{counts['traced'] + counts['finished']} of {total} solo runs done, {counts['running']} running, "
          f"{counts['stopped']} stopped part-way (a run without --status resumes them), {counts['not started']} not started")
    print(f"cells with every solo run traced: {complete['seeds 1-3'][0]} of {complete['seeds 1-3'][1]} on seeds 1-3, "
          f"{complete['seeds 4-5'][0]} of {complete['seeds 4-5'][1]} on seeds 4-5")


def solo_command(args: Args, env_id: str, seed: int, agent: int) -> list[str]:
    """The command of agent `agent`'s solo run: all M agents built, only this one ever selected."""
    return ppo_command(args, env_id, seed, solo_run_dir(args, env_id, seed, agent),
                       ["--selector", "fixed", "--fixed-agent", str(agent), "--exp-name", f"solo{agent}"])


def run_jobs(jobs: list[tuple], parallel: int) -> None:
    """Run (name, command, log path[, call when done]) jobs, `parallel` at a time; stop with one
    line if one fails."""
    if not jobs:
        return

    def one(job):
        name, cmd, log, *when_done = job
        os.makedirs(os.path.dirname(log), exist_ok=True)
        t0 = time.time()
        with open(log, "a") as f:  # a resumed run's log goes on after the stopped part's
            rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=os.path.dirname(log))
        print(f"  {name}: {'ok' if rc == 0 else f'FAILED (exit {rc}), see {log}'} in {time.time() - t0:.0f} s",
              flush=True)
        if rc == 0 and when_done:
            when_done[0]()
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
            for i, label in enumerate(agent_labels(args)):
                parent = solo_run_dir(args, env_id, seed, i)
                if has_trace(args, env_id, seed, i):
                    continue
                finished = finished_run(parent)
                if finished:
                    save_trace(args, env_id, seed, i, finished)
                    continue
                cmd = start_or_resume(solo_command(args, env_id, seed, i), parent, args.torch_threads)
                done = (lambda e=env_id, s=seed, a=i, p=parent: save_trace(args, e, s, a, finished_run(p)))
                resumed = " (resumed)" if "--resume" in cmd else ""
                jobs.append((f"{env_id} seed {seed} solo {label}{resumed}", cmd, os.path.join(parent, "log.txt"), done))
    run_jobs(jobs, args.jobs)


def read_rounds(run_dir: str) -> list[dict]:
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        return [{"global_step": int(r["global_step"]), "agent": int(r["agent"]),
                 "episodic_return": float(r["episodic_return"]), "episodic_length": int(r["episodic_length"])}
                for r in csv.DictReader(f)]


def final_return(rounds: list[dict], total_timesteps: int) -> float:
    """Mean return of the episodes that end in the last LAST_FRACTION of the budget (the last
    episode that ends before it, if none does)."""
    cutoff = (1.0 - LAST_FRACTION) * total_timesteps
    late = [r["episodic_return"] for r in rounds if r["global_step"] > cutoff]
    return float(np.mean(late)) if late else float(rounds[-1]["episodic_return"])


def parse_setup(spec: str) -> tuple[str, list[str]]:
    name, sep, flags = spec.partition(":")
    if not sep or not name.strip():
        sys.exit(f"error: --extra-setups takes \"NAME: FLAGS\", got {spec!r}")
    return name.strip(), flags.split()


def build_from_flags(flags: list[str], env_id: str, seed: int, args: Args):
    """The selector and normaliser that ppo_mujoco_modsel.py builds from these flags: the script's
    own parse_args and selector_from_args."""
    import gymnasium as gym

    import ppo_mujoco_modsel as ppo
    from command_line import selector_from_args

    names, flags = split_candidates(flags)
    candidates = candidate_flags(args) if names is None else agents_flags(args, names)
    run_args, agents = ppo.parse_args(["--env-id", env_id, "--seed", str(seed), "--total-timesteps",
                                       str(args.total_timesteps), *candidates, *flags])
    selector, normalizer, _ = selector_from_args(run_args, len(agents), gym.spec(env_id).max_episode_steps)
    return selector, normalizer


def default_settings(args: Args) -> dict:
    """What the "default" set-up (no selector flags) is today: the selector and its settings, so
    that a results.json read back later says which default its "default" scores belong to."""
    from model_selectors import selector_param_names

    selector, normalizer = build_from_flags([], args.envs[0], 1, args)
    settings = {"selector": selector.name, "return_normalization": normalizer.mode}
    for name in sorted(selector_param_names(selector.name) - {"horizon"}):  # the horizon follows the env
        value = getattr(selector, name, None)
        if isinstance(value, (bool, int, float, str)):
            settings[name] = value
    return settings


def pool_trace(args: Args, env_id: str, seed: int, name: str) -> list[dict] | None:
    task_args, index = pool_source(args, name)
    return solo_trace(task_args, env_id, seed, index)


def replay(flags: list[str], traces: list[list[dict]], env_id: str, seed: int, args: Args, build=None):
    """The selector run these flags give, re-played from the solo runs' episodes (exact: agent i's
    k-th episode in any run is its solo run's k-th). `build(flags, env_id, seed, args)` gives the
    selector and normaliser the script would build (None: ppo_mujoco_modsel.py's). Returns (its
    rounds, recommended agent, how sure the run says it is: model_selectors.recommendation_certainty)."""
    from model_selectors import observe_return, recommendation_certainty

    selector, normalizer = (build or build_from_flags)(flags, env_id, seed, args)
    played, steps = [0] * len(traces), [0] * len(traces)
    rounds, global_step = [], 0
    while global_step < args.total_timesteps:
        selector.set_progress(global_step / args.total_timesteps)
        i = selector.sample()
        if played[i] == len(traces[i]):
            break  # its next episode is the one the solo run's budget cut short: so is this run's
        episode = traces[i][played[i]]
        played[i] += 1
        global_step += episode["episodic_length"]
        if global_step > args.total_timesteps:
            break  # cut short by the budget, not reported (selection_loop.run_selection)
        steps[i] += episode["episodic_length"]
        observe_return(selector, normalizer, i, episode["episodic_return"])
        rounds.append({**episode, "agent": i, "global_step": global_step})
    return rounds, selector.recommend(), recommendation_certainty(selector, agent_steps=steps)


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle half, trimming int(n/4) from each end."""
    v = np.sort(np.asarray(values, dtype=np.float64).ravel())
    cut = int(0.25 * len(v))
    return float(v[cut:len(v) - cut].mean())


def bootstrap_interval(per_env: dict[str, list[float]], statistic, reps: int, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of `statistic` over a stratified bootstrap: seeds are resampled
    with replacement within each env."""
    rng = np.random.default_rng(seed)
    stats = []
    for _ in range(reps):
        sample = [np.asarray(v)[rng.integers(len(v), size=len(v))] for v in per_env.values()]
        stats.append(statistic(np.concatenate(sample)))
    low, high = np.percentile(stats, [2.5, 97.5])
    return float(low), float(high)


def by_env(cells: list[dict], value) -> dict[str, list[float]]:
    """value(cell) for each cell, grouped by env in first-seen order: the strata of bootstrap_interval."""
    groups: dict[str, list[float]] = {}
    for cell in cells:
        groups.setdefault(cell["env"], []).append(value(cell))
    return groups


def iqm_by_group(groups: dict[str, list[dict]], setups: list[str], reps: int) -> dict:
    """Per group of cells (e.g. seeds 1-3 and 4-5) and set-up: IQM of the cells' normalised
    scores (cell["score"][setup]), its stratified bootstrap interval, and the number of cells.
    A set-up is summarised over the cells it has a score on, and left out of a group where it
    has none."""
    out = {}
    for name, group in groups.items():
        out[name] = {}
        for s in setups:
            ran = [c for c in group if s in c["score"]]
            if ran:
                out[name][s] = {"iqm": iqm([c["score"][s] for c in ran]),
                                "ci": bootstrap_interval(by_env(ran, lambda c, s=s: c["score"][s]), iqm, reps),
                                "cells": len(ran)}
    return {name: by_setup for name, by_setup in out.items() if by_setup}


def paired_difference(per_env: dict[str, list[float]], reps: int) -> tuple[float, tuple[float, float], int, int]:
    """Per-cell differences between two set-ups run on the same cells, grouped by env: their mean,
    its 95% stratified bootstrap interval, how many are above zero, and how many there are."""
    flat = np.concatenate([np.asarray(v, dtype=np.float64) for v in per_env.values()])
    return float(flat.mean()), bootstrap_interval(per_env, np.mean, reps), int((flat > 0).sum()), int(flat.size)


def score_all(args: Args, setups: dict[str, list[str]]) -> dict:
    """Every set-up on every env and seed: final return, normalised score (on the task's
    candidates' solo runs, whatever a set-up selects over), shares, recommendation. A cell is
    scored once every solo run that some set-up needs is there."""
    cells = []
    labels = agent_labels(args)
    needed = list(dict.fromkeys([*labels, *[n for flags in setups.values() for n in setup_candidates(args, flags)]]))
    for env_id in args.envs:
        for seed in args.seeds:
            pool = {name: pool_trace(args, env_id, seed, name) for name in needed}
            if not all(pool.values()):
                continue  # this cell's solo runs are not finished yet
            traces = [pool[name] for name in labels]
            solo = [final_return(t, args.total_timesteps) for t in traces]
            best, worst = max(solo), min(solo)
            span = best - worst if best > worst else 1.0
            cell = {"env": env_id, "seed": seed, "solo_final": solo, "best_solo": int(np.argmax(solo)), "runs": {},
                    "pool_final": {n: final_return(t, args.total_timesteps) for n, t in pool.items()
                                   if n not in labels}}
            for name, flags in setups.items():
                candidates = setup_candidates(args, flags)
                rounds, rec, certainty = replay(flags, [pool[n] for n in candidates], env_id, seed, args)
                final = final_return(rounds, args.total_timesteps)
                agents = np.array([r["agent"] for r in rounds])
                late = agents[[r["global_step"] > (1 - LAST_FRACTION) * args.total_timesteps for r in rounds]]
                rec_returns = [r["episodic_return"] for r in rounds if r["agent"] == rec][-10:]
                rec_final = float(np.mean(rec_returns))
                cell["runs"][name] = {
                    "candidates": candidates,
                    "final_return": final,
                    "score": (final - worst) / span,
                    "share": [float(np.mean(agents == i)) for i in range(len(candidates))],
                    "late_share": [float(np.mean(late == i)) if len(late) else 0.0 for i in range(len(candidates))],
                    "recommended": rec,
                    "recommended_return": rec_final,
                    "recommended_score": (rec_final - worst) / span,
                    "rounds": len(rounds),
                    "separated": certainty["separated"],
                    "contenders": certainty["contenders"],
                    "untested": certainty["untested"],
                }
            cells.append(cell)
    return {"cells": cells, "setups": setups}


def summarise(result: dict, args: Args) -> list[dict]:
    """Per set-up: per-env mean score with its 95% bootstrap interval, and the IQM over all cells."""
    rows = []
    for name in result["setups"]:
        per_env = {}
        for cell in result["cells"]:
            per_env.setdefault(cell["env"], []).append(cell["runs"][name]["score"])
        if not per_env:
            continue
        every = [cell["runs"][name] for cell in result["cells"]]
        best = [best_candidate(r, c, args) for r, c in zip(every, result["cells"])]
        row = {"setup": name, "envs": {}, "iqm": iqm(np.concatenate(list(per_env.values()))),
               "iqm_ci": bootstrap_interval(per_env, iqm, args.bootstrap),
               "best_share": float(np.mean([0.0 if b is None else r["share"][b] for r, b in zip(every, best)])),
               "recommends_best": float(np.mean([r["recommended"] == b for r, b in zip(every, best)])),
               "recommended_score": float(np.mean([r["recommended_score"] for r in every]))}
        for env_id, scores in per_env.items():
            row["envs"][env_id] = {"mean": float(np.mean(scores)),
                                   "ci": bootstrap_interval({env_id: scores}, np.mean, args.bootstrap),
                                   "n": len(scores)}
        # the bad case a user meets: the worst env's mean, and how many cells end below half-way
        row["worst_env"] = min(row["envs"], key=lambda e: row["envs"][e]["mean"])
        row["worst_env_mean"] = row["envs"][row["worst_env"]]["mean"]
        row["below_half"] = float(np.mean([r["score"] < 0.5 for r in every]))
        # How sure the runs say they are (model_selectors.recommendation_certainty), on the cells
        # scored here: a cell taken from an earlier results.json (--with-cells) keeps the verdict of
        # the rule it was scored with.
        judged = [(r, b) for r, c, b in zip(every, result["cells"], best) if "from" not in c]
        separated = [r["recommended"] == b for r, b in judged if r["separated"]]
        row["judged_cells"] = len(judged)
        row["separated_share"] = len(separated) / len(judged) if judged else None
        row["separated_right"] = float(np.mean(separated)) if separated else None
        # the best solo agent is the recommendation or one the run could not rule out (a contender
        # or untested; cells scored before "untested" existed count contenders only)
        row["best_not_ruled_out"] = (float(np.mean([
            b in (r["recommended"], *r["contenders"], *r.get("untested", [])) for r, b in judged]))
            if judged else None)
        rows.append(row)
    # Set-ups are compared cell by cell: every set-up replays the same solo runs, so the default's
    # score minus another's on the same cell is a paired difference, with less noise than two IQMs.
    if "default" in result["setups"]:
        for row in rows:
            gaps = by_env(result["cells"], lambda c, name=row["setup"]: c["runs"]["default"]["score"]
                          - c["runs"][name]["score"])
            mean, ci, higher, count = paired_difference(gaps, args.bootstrap)
            row["default_minus"] = {"mean": mean, "ci": ci, "default_higher": higher, "cells": count}
    return rows


def best_candidate(run: dict, cell: dict, args: Args) -> int | None:
    """Where the cell's best solo candidate is among this run's candidates (None: not one of them)."""
    labels = agent_labels(args)
    candidates = run.get("candidates", labels)  # runs scored before --candidates hold the task's
    best = labels[cell["best_solo"]]
    return candidates.index(best) if best in candidates else None


def read_results(path: str, flag: str, script: str = "selection_benchmark.py") -> dict:
    """An earlier results.json of `script`'s, or a one-line exit that names the file."""
    try:
        with open(path) as f:
            results = json.load(f)
    except (OSError, ValueError) as error:
        sys.exit(f"error: {flag} {path}: cannot read it as a results.json ({error.__class__.__name__})")
    if not isinstance(results, dict) or "cells" not in results or "args" not in results:
        sys.exit(f"error: {flag} {path} is not a results.json of scripts/{script}")
    return results


def group_cells(cells: list[dict]) -> dict[str, list[dict]]:
    """The two seed groups a default is judged on apart: seeds 1-3, on which set-ups are compared
    and chosen, and seeds 4-5, which were not looked at while choosing."""
    return {"seeds 1-3": [c for c in cells if c["seed"] in CHOOSING_SEEDS],
            "seeds 4-5": [c for c in cells if c["seed"] not in CHOOSING_SEEDS]}


def mean_raw(cells: list[dict], setup: str) -> dict[str, float]:
    """Per env, the set-up's mean final return (raw, in the env's own units)."""
    return {env: float(np.mean(v)) for env, v in by_env(cells, lambda c: c["runs"][setup]["final_return"]).items()}


def against_targets(result: dict, rows: list[dict], other_task_cells: list[dict] = ()) -> dict:
    """Each set-up against the single runs a user would make instead (ALONE) and against the
    grid and the paper's D3RB: its IQM on each seed group at least both single runs', its mean raw
    return at least the better single run's on an env (counted), a mean score >= MIN_ENV_MEAN on
    every env, and an IQM above round robin's and D3RB's. "pick" is the selecting set-up (at least
    MIN_CANDIDATES candidates, neither round robin nor one agent) whose IQM is furthest above the better single run's, on the worse
    of the two seed groups. `other_task_cells` (another --task's cells) join the seed groups."""
    cells = [*result["cells"], *other_task_cells]
    groups = group_cells(cells)
    group_iqm = {row["setup"]: {g: iqm([c["runs"][row["setup"]]["score"] for c in members]) if members else None
                                for g, members in groups.items()} for row in rows}
    overall = {row["setup"]: row["iqm"] for row in rows}
    alone = [name for name in ALONE if name in overall]
    raw = {row["setup"]: mean_raw(result["cells"], row["setup"]) for row in rows}
    table = []
    for row in rows:
        name = row["setup"]
        flags = result.get("setups", {}).get(name, [])
        grid_or_solo = any(a == "--selector" and b in ("round_robin", "fixed") for a, b in zip(flags, flags[1:]))
        agents = len(result["cells"][0]["runs"][name]["share"]) if result["cells"] else 0  # a share per candidate
        entry = {"setup": name, "worst_env": row["worst_env"], "worst_env_mean": row["worst_env_mean"],
                 "selects": not grid_or_solo and agents >= MIN_CANDIDATES}
        missed = []
        for group, members in groups.items():
            scores = [c["runs"][name]["score"] for c in members]
            entry[group] = {"cells": len(scores), "iqm": group_iqm[name][group],
                            "below_half": int(sum(s < 0.5 for s in scores))}
            for other in alone:
                if scores and other != name and group_iqm[name][group] < group_iqm[other][group] - 1e-12:
                    missed.append(f"IQM below {other} on {group}")
        if alone:
            better = {env: max(raw[other][env] for other in alone) for env in raw[name]}
            entry["raw_wins"] = int(sum(raw[name][env] >= better[env] - 1e-9 for env in raw[name]))
            entry["raw_envs"] = len(raw[name])
            if name not in alone and entry["raw_wins"] < RAW_WINS * entry["raw_envs"] / len(BROAD_ENVS):
                missed.append(f"raw return at least the better single run's on only {entry['raw_wins']} of "
                              f"{entry['raw_envs']} envs")
            worse_gap = [group_iqm[name][g] - max(group_iqm[o][g] for o in alone) for g in groups
                         if group_iqm[name][g] is not None]
            entry["gap_to_better_alone"] = min(worse_gap) if worse_gap else None
        if row["worst_env_mean"] < MIN_ENV_MEAN:
            missed.append(f"{row['worst_env']} below {MIN_ENV_MEAN}")
        for other in ("round_robin", "d3rb (paper)"):
            if other in overall and other != name and overall[name] <= overall[other]:
                missed.append(f"not above {other}")
        entry["missed"] = missed
        table.append(entry)
    meeting = [e["setup"] for e in table if not e["missed"] and e["setup"] not in alone
               and all(e[g]["cells"] for g in groups)]
    ranked = [e for e in table if e["selects"] and e.get("gap_to_better_alone") is not None]
    pick = max(ranked, key=lambda e: e["gap_to_better_alone"])["setup"] if ranked else None
    return {"setups": table, "meet_all": meeting, "pick": pick, "other_task_cells": len(other_task_cells),
            "alone": alone}


def targets_markdown(targets: dict) -> list[str]:
    def group(g: dict) -> str:
        return "–" if not g["cells"] else f"{g['iqm']:.2f} ({g['below_half']} of {g['cells']})"
    both = (f" The two IQM columns include {targets['other_task_cells']} cells of the other task (--targets-with)."
            if targets["other_task_cells"] else "")
    names = list(group_cells([]))
    lines = ["", f"Against the single runs a user would make instead ({', '.join(targets['alone']) or 'none scored'}): "
             f"the IQM on each seed group, in brackets the cells below 0.5; the envs where the mean raw return is at "
             f"least the better single run's; what a default must also meet: ≥ {MIN_ENV_MEAN} on every env and an "
             f"IQM above round robin's and the paper's D3RB's.{both}", "",
             f"| set-up | IQM, {names[0]} | IQM, {names[1]} | raw return ≥ the better single run | worst env "
             f"| falls short on |", "|---|---:|---:|---:|---|---|"]
    for e in targets["setups"]:
        wins = f"{e['raw_wins']} of {e['raw_envs']}" if "raw_wins" in e else "–"
        lines.append(f"| {e['setup']} | {group(e[names[0]])} | {group(e[names[1]])} | {wins} "
                     f"| {e['worst_env_mean']:.2f} ({e['worst_env']}) | {'; '.join(e['missed']) or 'nothing'} |")
    lines += ["", f"Meets all of it: {', '.join(targets['meet_all']) or 'no set-up'}. Furthest above the better "
              f"single run on the worse seed group (selecting set-ups, at least {MIN_CANDIDATES} candidates): "
              f"{targets['pick'] or '–'}."]
    return lines


def raw_markdown(result: dict, setups: list[str]) -> list[str]:
    """Mean raw final return per env, beside CleanRL's published figures for its default config."""
    cells = result["cells"]
    envs = list(dict.fromkeys(c["env"] for c in cells))
    best = {env: float(np.mean(v)) for env, v in by_env(cells, lambda c: max(c["solo_final"])).items()}
    lines = ["", "Mean raw final return per env (the runs' own units), beside the best candidate alone on each "
             "cell and CleanRL's published 1M-step figures for its default config:", "",
             "| | " + " | ".join(envs) + " |", "|---|" + "---:|" * len(envs),
             "| CleanRL, published | " + " | ".join(f"{CLEANRL_PUBLISHED[e]:,}" if e in CLEANRL_PUBLISHED else "–"
                                                 for e in envs) + " |",
             "| best candidate alone, per cell | " + " | ".join(f"{best[e]:,.0f}" for e in envs) + " |"]
    for name in setups:
        raw = mean_raw(cells, name)
        lines.append(f"| {name} | " + " | ".join(f"{raw[e]:,.0f}" for e in envs) + " |")
    return lines


def paired(row: dict) -> str:
    """The default's score minus this set-up's, mean over cells [95% CI], and on how many cells the default is higher."""
    if "default_minus" not in row or row["setup"] == "default":
        return "–"
    d = row["default_minus"]
    return f"{d['mean']:+.2f} [{d['ci'][0]:+.2f}, {d['ci'][1]:+.2f}], {d['default_higher']} of {d['cells']}"


def fraction(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def markdown(rows: list[dict], result: dict, args: Args, targets: dict) -> str:
    envs = list(dict.fromkeys(c["env"] for c in result["cells"]))
    seeds = sorted({c["seed"] for c in result["cells"]})
    lines = [f"Score = (R − worst solo) / (best solo − worst solo), R = mean return of the episodes ending in the "
             f"last {LAST_FRACTION:.0%} of {args.total_timesteps:,} steps; seeds {', '.join(map(str, seeds))}; "
             f"mean [95% bootstrap interval]; \"default minus this\": the default's score minus the set-up's on "
             f"the same cell, mean [95% interval], and the cells where the default is higher.", "",
             "| set-up | " + " | ".join(envs) + " | IQM, all cells | worst env | cells < 0.5 | default minus this, "
             "paired | rounds to best solo | recommends best solo | recommended agent's score | says separated "
             "| best when separated | best not ruled out |",
             "|---|" + "---:|" * (len(envs) + 10)]
    for row in rows:
        env_cells = [f"{row['envs'][e]['mean']:.2f} [{row['envs'][e]['ci'][0]:.2f}, {row['envs'][e]['ci'][1]:.2f}]"
                     if e in row["envs"] else "–" for e in envs]
        lines.append(f"| {row['setup']} | " + " | ".join(env_cells) +
                     f" | {row['iqm']:.2f} [{row['iqm_ci'][0]:.2f}, {row['iqm_ci'][1]:.2f}] "
                     f"| {row['worst_env_mean']:.2f} ({row['worst_env']}) | {row['below_half']:.2f} | {paired(row)} "
                     f"| {row['best_share']:.2f} "
                     f"| {row['recommends_best']:.2f} | {row['recommended_score']:.2f} | {fraction(row['separated_share'])} "
                     f"| {fraction(row['separated_right'])} | {fraction(row['best_not_ruled_out'])} |")
    judged = rows[0]["judged_cells"] if rows else 0
    if judged < len(result["cells"]):
        lines += ["", f"The last three columns count the {judged} cells scored here; the others, from an earlier "
                  f"results.json, keep the verdict of the rule they were scored with."]
    lines += targets_markdown(targets)
    lines += raw_markdown(result, [row["setup"] for row in rows])
    cells = result["cells"]
    lines += ["", "Per cell: score, and the agent the run recommends at the end (see summary.json's "
              "`recommended_by`) with that agent's own mean return over its last 10 episodes in the run:", "",
              "| set-up | " + " | ".join(f"{c['env']} s{c['seed']}" for c in cells) + " |",
              "|---|" + "---:|" * len(cells)]
    for row in rows:
        entries = []
        for c in cells:
            run = c["runs"][row["setup"]]
            entries.append(f"{run['score']:.2f} ({run.get('candidates', agent_labels(args))[run['recommended']]}: "
                           f"{run['recommended_return']:.0f})")
        lines.append(f"| {row['setup']} | " + " | ".join(entries) + " |")
    lines += ["", "Solo final returns (the grid), per cell:", "",
              "| env | seed | " + " | ".join(agent_labels(args)) + " |",
              "|---|---:|" + "---:|" * len(agent_labels(args))]
    for c in result["cells"]:
        lines.append(f"| {c['env']} | {c['seed']} | " + " | ".join(f"{r:.0f}" for r in c["solo_final"]) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(e for row in rows for e in row["envs"]))
    panels = envs + ["IQM, all cells"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 0.45 * len(rows) + 1.6), sharey=True,
                             sharex=True)
    axes = np.atleast_1d(axes)
    y = np.arange(len(rows))
    for ax, panel in zip(axes, panels):
        for k, row in enumerate(rows):
            if panel in row["envs"]:
                mean, (lo, hi) = row["envs"][panel]["mean"], row["envs"][panel]["ci"]
            elif panel == panels[-1]:
                mean, (lo, hi) = row["iqm"], row["iqm_ci"]
            else:
                continue
            ax.errorbar(mean, k, xerr=[[mean - lo], [hi - mean]], fmt="o", color="C3" if row["setup"] == "default" else "C0")
        ax.axvline(1.0, color="grey", lw=0.8, ls="--")
        ax.axvline(0.0, color="grey", lw=0.8, ls=":")
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel("score (1 = best solo)")
    axes[0].set_yticks(y, [row["setup"] for row in rows])
    axes[0].invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def verify(args: Args, setups: dict[str, list[str]], names: list[str]) -> None:
    """Run the named set-ups for real on the first env and seed; their rounds must equal the replay."""
    env_id, seed = args.envs[0], args.seeds[0]
    for name in names:
        moved = [n for k, n in enumerate(setup_candidates(args, setups[name])) if pool_source(args, n)[1] != k]
        if moved:
            sys.exit(f"error: --verify {name!r}: candidate {moved[0]} was traced at another index than it has in "
                     f"this set-up, so a real run seeds it differently; list POOL's candidates first, in order")
    jobs = []
    for name in names:
        parent = os.path.join(args.runs_dir, env_id, f"seed{seed}", "verify", name.replace(" ", "_"))
        if not finished_run(parent):
            jobs.append((f"{env_id} seed {seed} {name} (real run)",
                         ppo_command(args, env_id, seed, parent, setups[name]), os.path.join(parent, "log.txt")))
    run_jobs(jobs, args.jobs)
    for name in names:
        parent = os.path.join(args.runs_dir, env_id, f"seed{seed}", "verify", name.replace(" ", "_"))
        real = [(r["agent"], r["episodic_return"]) for r in read_rounds(finished_run(parent))]
        traces = [pool_trace(args, env_id, seed, n) for n in setup_candidates(args, setups[name])]
        replayed = [(r["agent"], r["episodic_return"]) for r in replay(setups[name], traces, env_id, seed, args)[0]]
        same = real == replayed
        print(f"verify {name}: real run {len(real)} rounds, replay {len(replayed)}: "
              f"{'identical' if same else 'DIFFERENT'}", flush=True)
        if not same:
            sys.exit(f"error: the replay of {name!r} differs from its real run; the scores cannot be trusted")


def apply_quick(args: Args) -> Args:
    """With --quick: the small benchmark's envs, seeds, rates and budget in place of the given ones."""
    if args.quick:
        args.envs, args.seeds = ["Pusher-v5"], [1, 2]
        args.learning_rates, args.total_timesteps = [1e-2, 1e-3, 1e-4], 3000
    return args


def main(args: Args) -> None:
    apply_quick(args)
    if args.task not in TASKS:
        sys.exit(f"error: unknown --task {args.task!r}; valid: {', '.join(TASKS)}")
    held_out = [e for e in args.envs if e.lower().startswith(HELD_OUT)]
    if held_out:
        sys.exit(f"error: {held_out[0]} is held out for verification (Walker2d, Ant): it is never benchmarked or tuned on")
    if args.traces_dir is None:
        args.traces_dir = os.path.join(args.runs_dir, "traces") if args.quick else os.path.join(REPO, "benchmark_traces")
    args.runs_dir, args.out_dir = os.path.abspath(args.runs_dir), os.path.abspath(args.out_dir)
    args.traces_dir = os.path.abspath(args.traces_dir)
    if args.status:
        print_status(args)
        return
    setups = {}
    if args.setups is None:
        args.setups = [name for name, flags in SETUPS.items()
                       if all(n in pool_names(args) for n in setup_candidates(args, flags))]
    for name in args.setups:
        if name not in SETUPS:
            sys.exit(f"error: unknown set-up {name!r}; valid: {', '.join(SETUPS)} (or use --extra-setups)")
        setups[name] = SETUPS[name]
    setups.update(parse_setup(spec) for spec in args.extra_setups)
    if args.task == "alternatives":  # traced to be selected over from the other tasks, not scored alone
        setups = {name: flags for name, flags in setups.items() if split_candidates(flags)[0] is None}
    pooled = {n for flags in setups.values() for n in setup_candidates(args, flags)} - set(agent_labels(args))
    for n in pooled:
        pool_source(args, n)  # an unknown name exits here, before any run
    os.makedirs(args.runs_dir, exist_ok=True)
    if not args.skip_runs:
        make_solo_runs(args)
        for task in dict.fromkeys(POOL[n][0] for n in pooled):
            make_solo_runs(dataclasses.replace(args, task=task))
    if args.runs_only:
        return
    unknown = [name for name in args.verify if name not in setups]
    if unknown:
        sys.exit(f"error: --verify {unknown[0]!r} is not a set-up being scored; valid: {', '.join(setups)}")
    # read before any scoring, so that a bad path is refused at once
    earlier = [(path, read_results(path, "--with-cells")) for path in args.with_cells]
    other_task_cells = []
    others = [(path, read_results(path, "--targets-with")) for path in args.targets_with]
    for path, other in others:
        if other["args"].get("task", "step_size") == args.task:
            sys.exit(f"error: --targets-with {path} is this task's ({args.task}); give the other task's results.json")
        for cell in other["cells"]:
            missing = [name for name in setups if name not in cell["runs"]]
            if missing:
                sys.exit(f"error: {path} has no {missing[0]!r} run for {cell['env']} seed {cell['seed']}; score that "
                         f"task with the same set-ups first")
            other_task_cells.append(cell)
    today = default_settings(args)
    for path, results in [*earlier, *others]:
        then = results.get("default_settings")
        if then is not None:  # an option the file predates was off when it was scored
            then = {**{k: v for k, v in today.items() if k not in then and v in (False, None)}, **then}
        if "default" in setups and then is None:
            print(f"note: {path} does not say which default it scored (it predates 2026-12-18); its \"default\" "
                  f"is taken to be today's, {today}", flush=True)
        if "default" in setups and then is not None and then != today:
            sys.exit(f"error: {path} scored \"default\" as {then}, but today's default is {today}; score its cells "
                     f"from traces, or leave the \"default\" set-up out")
    if args.verify:
        verify(args, setups, args.verify)
    result = score_all(args, setups)
    here = {(c["env"], c["seed"]) for c in result["cells"]}
    for path, results in earlier:
        for cell in results["cells"]:
            key = (cell["env"], cell["seed"])
            if key in here or cell["env"] not in args.envs or cell["seed"] not in args.seeds:
                continue
            missing = [name for name in setups if name not in cell["runs"]]
            if missing:
                sys.exit(f"error: {path} has no {missing[0]!r} run for {key[0]} seed {key[1]}; score it from "
                         f"traces or leave that set-up out")
            result["cells"].append({**cell, "runs": {name: cell["runs"][name] for name in setups},
                                    "from": os.path.basename(path)})
            here.add(key)
    result["cells"].sort(key=lambda c: (args.envs.index(c["env"]), c["seed"]))
    if not result["cells"]:
        sys.exit(f"error: no finished env/seed grid under {args.runs_dir} or {args.traces_dir}; "
                 f"run without --skip-runs first")
    rows = summarise(result, args)
    targets = against_targets(result, rows, other_task_cells)
    os.makedirs(args.out_dir, exist_ok=True)
    table = markdown(rows, result, args, targets)
    with open(os.path.join(args.out_dir, "results.md"), "w") as f:
        f.write(table)
    with open(os.path.join(args.out_dir, "results.json"), "w") as f:
        json.dump({"summary": rows, "targets": targets, **result, "args": vars(args), "default_settings": today}, f,
                  indent=1)
    plot(rows, os.path.join(args.out_dir, "selection_benchmark.png"))
    print(table)
    print(f"results in {args.out_dir}", flush=True)


if __name__ == "__main__":
    from command_line import exit_on_error

    with exit_on_error():  # a bad flag of the runs it builds: one line
        main(tyro.cli(Args))
