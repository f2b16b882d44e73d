"""The paper's figures and table from a folder of runs.

Reads every run under --runs-dir (a folder holding summary.json and the
TensorBoard event file that ppo_mujoco_modsel.py / dqn_atari_modsel.py write),
groups the runs by (env, configuration) and writes to --out-dir:

- returns.png: episodic return against global steps, mean +- std over seeds,
  one panel per env, each selector's curve beside each solo agent's
  (the paper's Figures 1 and 2);
- selection_<selector>.png: per env, the share of rounds each agent received in
  successive windows of training, as a stacked area (the selection statistics);
- allocation.md and allocation_<selector>.csv: the fraction of rounds per agent
  per env, mean over seeds, largest in bold (the paper's Table 1).

A configuration is the selector with its list of agent labels; a run with
`--selector fixed` (or a single agent) is the solo run of the agent it trained.

One run beside its candidates trained alone (the README's figure): --run names a run folder
holding rounds.csv and summary.json (no event file needed), --solo-traces a folder of the
candidates' solo runs as the selection benchmark keeps them (solo<i>.csv.gz: each episode's
return and length), and --out the PNG. The upper panel is the run's return and each solo run's,
both against steps; the lower one shows which agent played each round.

    python scripts/plot_results.py --run docs/figures/data/hopper_seed5_default --smooth 20 \
        --solo-traces benchmark_traces/step_size/Hopper-v4/seed5 --out docs/figures/default_run_hopper.png
"""

import csv
import gzip
import json
import os
import re
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Optional

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


@dataclass
class Args:
    runs_dir: str = "runs"
    """folder searched (recursively) for runs"""
    out_dir: Optional[str] = None
    """where the figures and tables go (None: RUNS_DIR/plots)"""
    envs: Optional[list[str]] = None
    """only these env ids (None: all found)"""
    selectors: Optional[list[str]] = None
    """only these selectors; solo runs stay as the reference curves (None: all found)"""
    smooth: int = 10
    """moving average over this many episodes of a run before averaging over seeds (1: none)"""
    grid_points: int = 200
    """points of the common step grid the seeds' curves are interpolated onto"""
    windows: int = 20
    """successive windows of training in the selection-statistics figures"""
    dpi: int = 120
    """resolution of the PNGs"""
    run: Optional[str] = None
    """one run's folder (rounds.csv and summary.json): draw it beside its candidates' solo runs
    into --out, instead of the figures of --runs-dir"""
    solo_traces: Optional[str] = None
    """with --run: the folder of the candidates' solo runs, solo<i>.csv.gz (as benchmark_traces/ keeps them)"""
    solo_trace_files: Optional[list[str]] = None
    """with --run: each candidate's solo trace file, in the run's agent order, when they come from
    several benchmark tasks (a file solo<k>.csv.gz must hold its task's agent k, the run's agent there)"""
    out: Optional[str] = None
    """with --run: the PNG to write (None: RUN/run_and_solo.png)"""


@dataclass
class Run:
    path: str
    env_id: str
    seed: int
    selector: str
    labels: list[str]
    solo_label: Optional[str]  # set for solo runs: the one agent that trained
    fractions: np.ndarray  # share of rounds per agent, from summary.json
    return_steps: np.ndarray
    returns: np.ndarray
    choice_steps: np.ndarray
    choices: np.ndarray  # the agent index picked in each round
    config: tuple = field(default=())


def warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr)


def fail(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(2)


def find_run_dirs(runs_dir: str) -> list[str]:
    found = []
    for folder, subfolders, files in os.walk(runs_dir):
        subfolders[:] = sorted(d for d in subfolders if not d.startswith("_") and d != "plots")
        if "summary.json" in files or any(f.startswith("events.out.tfevents") for f in files):
            found.append(folder)
    return found


def scalar_series(events: EventAccumulator, tag: str) -> tuple[np.ndarray, np.ndarray]:
    if tag not in events.Tags()["scalars"]:
        return np.zeros(0), np.zeros(0)
    points = events.Scalars(tag)
    return np.array([p.step for p in points], dtype=float), np.array([p.value for p in points], dtype=float)


def load_run(path: str) -> Run:
    """Reads one run; raises ValueError with the reason it cannot be used."""
    summary_path = os.path.join(path, "summary.json")
    if not os.path.exists(summary_path):
        raise ValueError("no summary.json (the run did not finish, or crashed)")
    try:
        with open(summary_path) as f:
            summary = json.load(f)
        run_args = summary["args"]
        agents = summary["agents"]
        labels = [str(label) for label in summary["agent_labels"]]
        selector = summary["selector"]
        rounds = int(summary["rounds"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"unreadable summary.json ({type(e).__name__}: {e})") from None
    if not any(f.startswith("events.out.tfevents") for f in os.listdir(path)):
        raise ValueError("no TensorBoard event file")

    events = EventAccumulator(path, size_guidance={"scalars": 0})
    try:
        events.Reload()
    except Exception as e:  # the reader raises various errors on a corrupt file
        raise ValueError(f"damaged event file ({type(e).__name__}: {e})") from None
    return_steps, returns = scalar_series(events, "charts/episodic_return")
    choice_steps, choices = scalar_series(events, "selector/agent")
    # TensorBoard's reader stops quietly at a truncated or corrupt record, so
    # compare what it read with the round count the run itself wrote.
    if len(choices) != rounds or len(returns) != rounds:
        raise ValueError(
            f"damaged or incomplete event file: {len(choices)} of the {rounds} rounds in summary.json are readable"
        )

    fractions = np.array([float(agent["fraction"]) for agent in agents])
    solo_label = None
    if selector == "fixed" or len(labels) == 1:
        trained = int(run_args.get("fixed_agent", 0)) if selector == "fixed" else 0
        if rounds > 0:
            trained = int(np.argmax([agent["rounds"] for agent in agents]))
        solo_label = labels[trained]
    env_id = run_args.get("env_id") or os.path.basename(path).split("__")[0]
    return Run(
        path=path,
        env_id=env_id,
        seed=int(run_args.get("seed", 0)),
        selector=selector,
        labels=labels,
        solo_label=solo_label,
        fractions=fractions,
        return_steps=return_steps,
        returns=returns,
        choice_steps=choice_steps,
        choices=choices.astype(int),
    )


def agent_names(labels: list[str]) -> list[str]:
    """The agents' labels, numbered when some repeat (self-model selection)."""
    if len(set(labels)) == len(labels):
        return list(labels)
    return [f"{i}: {label}" for i, label in enumerate(labels)]


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.=+-]+", "_", text).strip("_")


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` values (fewer at the start)."""
    if window <= 1 or len(values) == 0:
        return values
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (cumulative[1:] - cumulative[np.arange(1, len(values) + 1) - counts]) / counts


def mean_curve(runs: list[Run], smooth: int, grid_points: int):
    """Seeds interpolated onto one step grid, over the steps every seed covers."""
    usable = [r for r in runs if len(r.returns) >= 2]
    if not usable:
        return None
    start = max(r.return_steps[0] for r in usable)
    stop = min(r.return_steps[-1] for r in usable)
    if stop <= start:
        return None
    grid = np.linspace(start, stop, grid_points)
    curves = np.stack([np.interp(grid, r.return_steps, moving_average(r.returns, smooth)) for r in usable])
    return grid, curves.mean(axis=0), curves.std(axis=0), how_many(usable)


def how_many(runs: list[Run]) -> str:
    """'3 seeds', or '13 runs, 1 seed' where runs repeat a seed."""
    seeds = len({r.seed for r in runs})
    if seeds == len(runs):
        return f"{seeds} seed{'s' if seeds != 1 else ''}"
    return f"{len(runs)} runs, {seeds} seed{'s' if seeds != 1 else ''}"


def panel_grid(count: int):
    columns = 2 if count == 4 else min(count, 3)
    rows = int(np.ceil(count / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(5.2 * columns, 3.8 * rows), squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes.flat


def step_axis(ax) -> None:
    """Global steps as 50k / 1.5M: full integers run into each other on a small panel."""
    def short(x, _pos):
        if abs(x) >= 1e6:
            return f"{x / 1e6:g}M"
        return f"{x / 1e3:g}k" if abs(x) >= 1e3 else f"{x:g}"

    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(short))
    ax.set_xlabel("global step")


def plot_returns(groups, envs, config_names, args: Args, out_path: str) -> None:
    fig, axes = panel_grid(len(envs))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    all_configs = sorted({config for env in envs for config in groups[env]}, key=lambda c: (c[0] == "solo", c))
    color_of = {config: colors[i % len(colors)] for i, config in enumerate(all_configs)}
    for ax, env in zip(axes, envs):
        for config in all_configs:
            if config not in groups[env]:
                continue
            curve = mean_curve(groups[env][config], args.smooth, args.grid_points)
            if curve is None:
                continue
            grid, mean, std, seeds = curve
            solo = config[0] == "solo"
            ax.plot(grid, mean, color=color_of[config], linestyle="--" if solo else "-",
                    linewidth=1.2 if solo else 2.0, label=f"{config_names[config]} ({seeds})")
            ax.fill_between(grid, mean - std, mean + std, color=color_of[config], alpha=0.15, linewidth=0)
        ax.set_title(env)
        step_axis(ax)
        ax.set_ylabel("episodic return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Return, mean ± std over seeds (solo agents dashed)")
    fig.tight_layout()
    fig.savefig(out_path, dpi=args.dpi)
    plt.close(fig)


def window_shares(runs: list[Run], num_agents: int, windows: int):
    """Share of rounds per agent in each window of global steps, mean over seeds."""
    stop = max(max(r.choice_steps.max(initial=0), r.return_steps.max(initial=0)) for r in runs)
    edges = np.linspace(0, stop, windows + 1)
    per_seed = []
    for run in runs:
        window_of = np.clip(np.searchsorted(edges, run.choice_steps, side="left") - 1, 0, windows - 1)
        counts = np.zeros((windows, num_agents))
        np.add.at(counts, (window_of, run.choices), 1)
        totals = counts.sum(axis=1, keepdims=True)
        per_seed.append(np.where(totals > 0, counts / np.maximum(totals, 1), np.nan))
    per_seed = np.stack(per_seed)
    seeds_with_rounds = (~np.isnan(per_seed[:, :, 0])).sum(axis=0)[:, None]
    with np.errstate(invalid="ignore"):
        shares = np.where(seeds_with_rounds > 0, np.nansum(per_seed, axis=0) / seeds_with_rounds, np.nan)
    # A window no seed finished a round in keeps the previous window's shares.
    for w in range(windows):
        if np.isnan(shares[w]).any():
            shares[w] = shares[w - 1] if w > 0 else np.nan
    first = next((w for w in range(windows) if not np.isnan(shares[w]).any()), None)
    if first is None:
        return None
    shares[:first] = shares[first]
    return (edges[:-1] + edges[1:]) / 2, shares


def plot_selection(groups, envs, config, name, args: Args, out_path: str) -> bool:
    envs_with = [env for env in envs if config in groups[env]]
    fig, axes = panel_grid(len(envs_with))
    drawn = False
    names = agent_names(list(config[1]))
    colors = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    for ax, env in zip(axes, envs_with):
        runs = groups[env][config]
        shares = window_shares(runs, len(names), args.windows)
        if shares is not None:
            centers, values = shares
            ax.stackplot(centers, values.T, labels=names, colors=[colors(i) for i in range(len(names))], alpha=0.85)
            drawn = True
        ax.set_title(f"{env} ({how_many(runs)})")
        step_axis(ax)
        ax.set_ylabel("share of rounds")
        ax.set_ylim(0, 1)
        ax.margins(x=0)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{name}: selection statistics over {args.windows} windows of training")
    fig.tight_layout()
    fig.savefig(out_path, dpi=args.dpi)
    plt.close(fig)
    return drawn


def allocation_rows(groups, envs, config):
    rows = []
    for env in envs:
        runs = groups[env].get(config)
        if runs:
            rows.append((env, np.mean([r.fractions for r in runs], axis=0), len(runs)))
    return rows


def write_allocation(rows, names, name, csv_path) -> str:
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_id", *names, "seeds"])
        for env, fractions, seeds in rows:
            writer.writerow([env, *[f"{x:.6f}" for x in fractions], seeds])
    lines = [f"### {name}: fraction of rounds per agent (mean over seeds)", "",
             "| Environment | " + " | ".join(names) + " | seeds |",
             "|---|" + "---|" * len(names) + "---|"]
    for env, fractions, seeds in rows:
        # Ties (round robin, or a selector that never left its balanced phase) are all bold.
        best = np.isclose(fractions, fractions.max(), rtol=0, atol=1e-9)
        cells = [f"**{x:.2f}**" if best[i] else f"{x:.2f}" for i, x in enumerate(fractions)]
        lines.append(f"| {env} | " + " | ".join(cells) + f" | {seeds} |")
    return "\n".join(lines) + "\n"


def read_rounds_csv(path: str) -> dict[str, np.ndarray]:
    """A run's rounds.csv (or rounds.csv.gz): one array per column."""
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rt", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} has no rounds")
    return {key: np.array([float(r[key]) for r in rows]) for key in ("global_step", "agent", "episodic_return")}


def read_solo_trace(path: str) -> tuple[dict, np.ndarray, np.ndarray]:
    """A solo trace: its settings (the first line, '# {json}'), the step at each episode's end
    and the episode's return."""
    with gzip.open(path, "rt") as f:
        first = f.readline()
        if not first.startswith("# "):
            raise ValueError(f"{path}: the first line should be '# {{settings}}'")
        settings = json.loads(first[2:])
        rows = list(csv.DictReader(f))
    returns = np.array([float(r["episodic_return"]) for r in rows])
    steps = np.cumsum([int(r["episodic_length"]) for r in rows])
    return settings, steps, returns


def agent_settings(spec: str) -> dict:
    """An agent's "key=value,..." spec or label as {key: value}, numbers as floats, so that a
    trace's "learning_rate=0.0001" and a run's label "lr=1e-04" compare equal."""
    settings = {}
    for item in filter(None, spec.split(",")):
        key, _, text = item.partition("=")
        try:
            value: float | str = float(text)
        except ValueError:
            value = text
        settings["lr" if key == "learning_rate" else key] = value
    return settings


def plot_run_and_solo(args: Args) -> str:
    """One run's return beside each candidate's solo run, and which agent played each round."""
    run_dir = args.run
    rounds_path = next((os.path.join(run_dir, name) for name in ("rounds.csv", "rounds.csv.gz")
                        if os.path.exists(os.path.join(run_dir, name))), None)
    if rounds_path is None or not os.path.exists(os.path.join(run_dir, "summary.json")):
        fail(f"--run {run_dir}: needs rounds.csv (or rounds.csv.gz) and summary.json")
    try:
        with open(os.path.join(run_dir, "summary.json")) as f:
            summary = json.load(f)
        labels = [str(label) for label in summary["agent_labels"]]
    except (OSError, ValueError, KeyError, TypeError) as e:
        fail(f"--run {run_dir}: unreadable summary.json ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
             f"the run did not finish writing it, so it cannot be plotted")
    try:
        rounds = read_rounds_csv(rounds_path)
    except (OSError, ValueError, KeyError, TypeError, EOFError) as e:
        fail(f"--run {run_dir}: unreadable {os.path.basename(rounds_path)} ({type(e).__name__}: "
             f"{str(e).splitlines()[0] if str(e) else ''}); it cannot be plotted")
    solo = {}
    if args.solo_trace_files:
        if len(args.solo_trace_files) != len(labels):
            fail(f"--solo-trace-files needs one file per agent ({len(labels)}: {', '.join(labels)}), "
                 f"got {len(args.solo_trace_files)}")
        for i, path in enumerate(args.solo_trace_files):
            index = re.search(r"solo(\d+)\.csv\.gz$", path)
            if not os.path.exists(path) or index is None:
                fail(f"--solo-trace-files: {path} is not a benchmark trace file solo<k>.csv.gz")
            settings, steps, returns = read_solo_trace(path)
            traced = settings.get("agents", [])[int(index.group(1))].replace("learning_rate=", "lr=")
            if agent_settings(traced) != agent_settings(labels[i]):
                fail(f"{path} is the solo run of {traced}, but the run's agent {i} is {labels[i]}")
            solo[i] = (steps, returns)
    elif args.solo_traces:
        for i in range(len(labels)):
            path = os.path.join(args.solo_traces, f"solo{i}.csv.gz")
            if not os.path.exists(path):
                fail(f"--solo-traces {args.solo_traces}: no solo{i}.csv.gz for agent {i} ({labels[i]})")
            settings, steps, returns = read_solo_trace(path)
            if settings.get("agents") not in (None, labels):
                fail(f"{path} was made with agents {settings.get('agents')}, the run has {labels}")
            solo[i] = (steps, returns)
    out = args.out or os.path.join(run_dir, "run_and_solo.png")
    colors = plt.get_cmap("tab10")
    recommended = summary.get("recommended_agent")
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8.0, 5.6), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1.3]})
    for i, (steps, returns) in solo.items():
        top.plot(steps, moving_average(returns, args.smooth), color=colors(i % 10), linestyle="--",
                 linewidth=1.0, alpha=0.8, label=f"{labels[i]} alone for the whole budget")
    top.plot(rounds["global_step"], moving_average(rounds["episodic_return"], args.smooth), color="black",
             linewidth=2.0, label=(f"one {summary['selector']} run: one policy, the update rules of all {len(labels)}"
                                   if summary["args"].get("shared_policy") else
                                   f"one {summary['selector']} run over all {len(labels)}"))
    env_id = summary.get("args", {}).get("env_id", "")
    seed = summary.get("args", {}).get("seed", "")
    top.set_title(f"{env_id} seed {seed}: return (mean of the last {args.smooth} episodes)", fontsize=10)
    top.set_ylabel("episodic return")
    top.grid(alpha=0.3)
    top.legend(fontsize=7, loc="upper left")
    agent = rounds["agent"].astype(int)
    bottom.scatter(rounds["global_step"], agent, c=[colors(a % 10) for a in agent], marker="|", s=40,
                   linewidths=0.6)
    bottom.set_yticks(range(len(labels)))
    bottom.set_yticklabels([f"{label} (kept)" if i == recommended else label for i, label in enumerate(labels)],
                           fontsize=7)
    bottom.set_ylim(len(labels) - 0.5, -0.5)
    bottom.set_ylabel("whose rule updated" if summary["args"].get("shared_policy") else "who played", fontsize=8)
    bottom.grid(alpha=0.3, axis="x")
    step_axis(bottom)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=args.dpi)
    plt.close(fig)
    return out


def main(argv: Optional[list[str]] = None) -> int:
    args = tyro.cli(Args, args=argv)
    if args.run is not None:
        if args.smooth < 1:
            fail("--smooth must be >= 1")
        print(f"wrote {plot_run_and_solo(args)}")
        return 0
    if not os.path.isdir(args.runs_dir):
        fail(f"runs dir {args.runs_dir} does not exist")
    if args.smooth < 1 or args.grid_points < 2 or args.windows < 1:
        fail("--smooth and --windows must be >= 1 and --grid-points >= 2")
    out_dir = args.out_dir or os.path.join(args.runs_dir, "plots")

    run_dirs = find_run_dirs(args.runs_dir)
    if not run_dirs:
        fail(f"no runs under {args.runs_dir} (a run is a folder with summary.json and a TensorBoard event file)")
    runs = []
    for path in run_dirs:
        try:
            runs.append(load_run(path))
        except ValueError as e:
            warn(f"skipping {path}: {e}")
    if not runs:
        fail(f"none of the {len(run_dirs)} run folders under {args.runs_dir} could be read (see the warnings above)")
    if args.envs:
        runs = [r for r in runs if r.env_id in args.envs]
    if args.selectors:
        runs = [r for r in runs if r.solo_label is not None or r.selector in args.selectors]
    if not runs:
        fail(f"no runs under {args.runs_dir} match --envs {args.envs} --selectors {args.selectors}")

    # Group by (env, configuration); solo runs of the same agent share a configuration.
    groups: dict[str, dict[tuple, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        run.config = ("solo", (run.solo_label,)) if run.solo_label is not None else (run.selector, tuple(run.labels))
        groups[run.env_id][run.config].append(run)
    envs = sorted(groups)
    configs = sorted({r.config for r in runs})
    selector_configs = [c for c in configs if c[0] != "solo"]
    # Name a selector configuration by its selector, adding its agents only where needed to tell two apart.
    selector_counts = defaultdict(int)
    for config in selector_configs:
        selector_counts[config[0]] += 1
    config_names = {}
    for config in configs:
        if config[0] == "solo":
            config_names[config] = f"{config[1][0]} (solo)"
        elif selector_counts[config[0]] > 1:
            config_names[config] = f"{config[0]} over {','.join(config[1])}"
        else:
            config_names[config] = config[0]

    os.makedirs(out_dir, exist_ok=True)
    written = []
    returns_path = os.path.join(out_dir, "returns.png")
    plot_returns(groups, envs, config_names, args, returns_path)
    written.append(returns_path)

    tables = []
    for config in selector_configs:
        name = config_names[config]
        selection_path = os.path.join(out_dir, f"selection_{slug(name)}.png")
        if plot_selection(groups, envs, config, name, args, selection_path):
            written.append(selection_path)
        else:
            warn(f"{name}: no finished rounds to show selection statistics for")
        rows = allocation_rows(groups, envs, config)
        csv_path = os.path.join(out_dir, f"allocation_{slug(name)}.csv")
        tables.append(write_allocation(rows, agent_names(list(config[1])), name, csv_path))
        written.append(csv_path)
    if tables:
        table_path = os.path.join(out_dir, "allocation.md")
        with open(table_path, "w") as f:
            f.write("\n".join(tables))
        written.append(table_path)
        print("\n".join(tables))

    print(f"read {len(runs)} runs: {len(envs)} envs, {len(configs)} configurations "
          f"({', '.join(config_names[c] for c in configs)})")
    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
