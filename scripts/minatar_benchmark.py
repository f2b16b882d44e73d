"""DQN architecture selection on MinAtar: the three MinAtar networks (dqn_atari_modsel.py's
minatar, minatar_deep, minatar_tiny), each alone, selected over independently, and trained
together on one replay memory, over MinAtar's five games.

Rows, per cell (game x seed), all at the same step budget:
  - each network alone: `--selector fixed --fixed-agent i`, all three built so that agent i's
    episodes are exactly its episodes in any run of the three (real runs, traced);
  - independent agents (`--no-share-replay`, the paper's set-up, with the script's selector)
    and round robin over them (the grid): replayed exactly from those solo traces, as
    scripts/selection_benchmark.py replays PPO's;
  - one shared memory that every network trains on (`--share-replay --train-agents all`, the
    script's default), and AdaQN's rule on it (`--shared-target`): real runs, since their
    networks learn from each other's games and no solo trace can replay them;
  - two variants of the selector, on independent agents (replayed) and on one shared memory
    (real runs): safe selection around MinAtar's network (`--selector-incumbent 0`) and a later
    last cut (`--selector-eta 2`).
Scores are normalised per cell to the worst (0) and best (1) network alone; IQM with stratified
bootstrap intervals and paired differences as the PPO benchmark computes them.

    python scripts/minatar_benchmark.py --runs --jobs 2 --seeds 1 2 3     # real runs, hours of CPU
    python scripts/minatar_benchmark.py                                    # score what is traced

Each finished run's rounds, with its summary's figures on the first line, are kept in
benchmark_traces/minatar/ (committed); a run stopped part-way resumes from its checkpoint.
"""

from __future__ import annotations

import json
import os
import sys
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import tyro

import selection_benchmark as grid

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DQN_SCRIPT = os.path.join(REPO, "dqn_atari_modsel.py")
GAMES = ("MinAtar/Asterix-v1", "MinAtar/Breakout-v1", "MinAtar/Freeway-v1", "MinAtar/Seaquest-v1",
         "MinAtar/SpaceInvaders-v1")
NETWORKS = ("minatar", "minatar_deep", "minatar_tiny")  # the script's MinAtar candidates, in its order
REFERENCE = "minatar"  # MinAtar's own DQN network: the run a MinAtar user makes instead
# independent agents (--no-share-replay): a solo run's episodes are then exactly what agent i
# plays in any run of the three, which is what the replays need
INDEPENDENT = ["--no-share-replay"]
SOLO = {f"{net} alone": [*INDEPENDENT, "--selector", "fixed", "--fixed-agent", str(i)]
        for i, net in enumerate(NETWORKS)}
# two variants of the script's selector, each tried on both kinds of memory
VARIANTS = {
    # safe selection around MinAtar's network (agent 0): kept unless another is ahead with confidence
    "safe": ["--selector-incumbent", "0"],
    # eta 2: the worst network dropped at 3/11 of the budget, the last choice at 7/11 instead of
    # 1/2; where every live network trains on every transition, judging later costs little
    "later cut": ["--selector-eta", "2"],
}
ALL_TRAIN = ["--share-replay", "--train-agents", "all"]
REPLAYED = {"independent agents": INDEPENDENT, "round robin": [*INDEPENDENT, "--selector", "round_robin"],
            **{f"independent agents, {v}": [*INDEPENDENT, *flags] for v, flags in VARIANTS.items()}}
DEFAULT = "shared memory, all train"  # what dqn_atari_modsel.py runs with no flags
SHARED = {DEFAULT: ALL_TRAIN, "AdaQN rule": [*ALL_TRAIN, "--shared-target"],
          **{f"{DEFAULT}, {v}": [*ALL_TRAIN, *flags] for v, flags in VARIANTS.items()}}
RUN = {**SOLO, **SHARED}  # the set-ups that are real runs


@dataclass
class Args:
    games: list[str] = field(default_factory=lambda: list(GAMES))
    """MinAtar ids"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds"""
    runs: bool = False
    """make the missing real runs first (otherwise only score the traces there are)"""
    jobs: int = 2
    """runs at a time, each with one torch thread"""
    total_timesteps: int = 100_000
    """the budget of every run"""
    extra_flags: list[str] = field(default_factory=list)
    """flags given to every run (e.g. --train-frequency 1)"""
    runs_dir: str = "runs/minatar_benchmark"
    """where the real runs go"""
    traces_dir: str = os.path.join(REPO, "benchmark_traces", "minatar")
    """where each finished run's rounds are kept (committed)"""
    out: str = os.path.join(REPO, "docs", "minatar_benchmark.json")
    """the scores, per cell and summarised"""
    reps: int = 2000
    """bootstrap resamples"""
    figure: Optional[str] = os.path.join(REPO, "docs", "figures", "minatar_curves.png")
    """the learning curves, one panel per game, each set-up's mean over the scored seeds (None: none)"""
    skip: list[str] = field(default_factory=list)
    """real set-ups that --runs leaves out (a cell is scored without them; the networks alone and
    the default are always run)"""


def slug(text: str) -> str:
    return text.replace("/", "-").replace(", ", "_").replace(" ", "_")


def trace_file(args: Args, setup: str, game: str, seed: int) -> str:
    return os.path.join(args.traces_dir, slug(setup), slug(game), f"seed{seed}.csv.gz")


def run_folder(args: Args, setup: str, game: str, seed: int) -> str:
    return os.path.join(args.runs_dir, slug(setup), slug(game), f"seed{seed}")


def keep_trace(args: Args, setup: str, game: str, seed: int, folder: str) -> None:
    """A finished run's rounds.csv (in `folder`), with its summary's figures on the first line."""
    summary = json.load(open(os.path.join(folder, "summary.json")))
    figures = {"flags": RUN[setup] + args.extra_flags, "total_timesteps": args.total_timesteps,
               "wall_time_s": summary["wall_time_s"], "recommended_label": summary["recommended_label"],
               "agent_updates": summary["agent_updates"], "gradient_step_ms": summary["gradient_step_ms"],
               "step_shares": [a["steps"] / summary["global_step"] for a in summary["agents"]],
               "shared_target_choices": summary.get("shared_target_choices")}
    grid.keep_run_trace(trace_file(args, setup, game, seed), folder, figures)


def run_job(args: Args, setup: str, game: str, seed: int) -> tuple:
    """selection_benchmark.run_jobs' job for one run: a new one, or the stopped one resumed."""
    folder = run_folder(args, setup, game, seed)
    cmd = grid.start_or_resume([sys.executable, DQN_SCRIPT, "--env-id", game, "--seed", str(seed),
                                "--total-timesteps", str(args.total_timesteps), "--torch-threads", "1",
                                "--runs-dir", folder, "--no-progress", *RUN[setup], *args.extra_flags], folder, 1)
    return (f"{setup}, {game} seed {seed}", cmd, os.path.join(folder, "log.txt"),
            lambda: keep_trace(args, setup, game, seed, grid.finished_run(folder)))


def build_dqn_selector(flags: list[str], env_id: str, seed: int, args: Args):
    """The selector and normaliser dqn_atari_modsel.py builds from these flags (for the replays)."""
    import dqn_atari_modsel as dqn
    import env_setup
    from command_line import selector_from_args

    run_args, agents = dqn.parse_args(["--env-id", env_id, "--seed", str(seed), "--total-timesteps",
                                       str(args.total_timesteps), *args.extra_flags, *flags])
    selector, normalizer, _ = selector_from_args(run_args, len(agents), env_setup.MINATAR_GAME_STEPS)
    return selector, normalizer


def score(args: Args) -> dict:
    """Every cell whose networks alone and default are traced; the other real set-ups where they are."""
    cells = []
    for game in args.games:
        for seed in args.seeds:
            paths = {s: trace_file(args, s, game, seed) for s in RUN}
            if not all(os.path.exists(paths[s]) for s in [*SOLO, DEFAULT]):
                continue
            traces = {s: grid.read_run_trace(p) for s, p in paths.items() if os.path.exists(p)}
            # a solo run's rounds are agent i's episodes, in order: what any run of the three gives it
            solo_episodes = [traces[s][1] for s in SOLO]
            raw = {s: grid.final_return(traces[s][1], args.total_timesteps) for s in traces}
            shares = {s: traces[s][0]["step_shares"] for s in traces}
            for name, flags in REPLAYED.items():
                rounds, _, _ = grid.replay(flags, solo_episodes, game, seed, args, build=build_dqn_selector)
                raw[name] = grid.final_return(rounds, args.total_timesteps)
                played = [sum(r["episodic_length"] for r in rounds if r["agent"] == i) for i in range(len(NETWORKS))]
                shares[name] = [p / max(1, sum(played)) for p in played]
            alone = [raw[s] for s in SOLO]
            low, high = min(alone), max(alone)
            span = high - low if high > low else 1.0
            cells.append({"game": game, "seed": seed, "raw": raw, "score": {k: (v - low) / span for k, v in raw.items()},
                          "step_shares": shares, "wall_time_s": {s: traces[s][0]["wall_time_s"] for s in traces},
                          "shared_target_choices": traces["AdaQN rule"][0]["shared_target_choices"]
                          if "AdaQN rule" in traces else None})
    return {"args": {"total_timesteps": args.total_timesteps, "extra_flags": args.extra_flags},
            "cells": cells, **summarise(cells, args.reps)}


def setups() -> list[str]:
    return [*SOLO, *REPLAYED, *SHARED]


def summarise(cells: list[dict], reps: int) -> dict:
    for c in cells:
        c["env"] = c["game"]  # selection_benchmark's helpers group cells by "env"
    groups = {"seeds 1-3": [c for c in cells if c["seed"] <= 3], "seeds 4-5": [c for c in cells if c["seed"] >= 4]}
    iqm = grid.iqm_by_group(groups, setups(), reps)
    # the shared set-ups also against independent agents: the choice of default between them
    comparisons = [(s, against) for s in [*REPLAYED, *SHARED] for against in (f"{REFERENCE} alone", "best alone")]
    comparisons += [(s, "independent agents") for s in SHARED]

    def paired_over(some: list[dict], comparisons: list[tuple[str, str]]) -> dict:
        out = {}
        for s, against in comparisons:
            def diff(c, s=s, against=against):
                other = max(c["score"][k] for k in SOLO) if against == "best alone" else c["score"][against]
                return c["score"][s] - other
            both = [c for c in some if s in c["score"] and against in [*c["score"], "best alone"]]
            if both:
                mean, ci, above, n = grid.paired_difference(grid.by_env(both, diff), reps)
                out[f"{s} minus {against}"] = {"mean": mean, "ci": ci, "higher_on": above, "cells": n}
        return out

    paired = paired_over(cells, comparisons)
    # the default's, seed group by seed group: a confirmation needs both
    default_paired = {name: paired_over(group, [(a, b) for a, b in comparisons if a == DEFAULT])
                      for name, group in groups.items() if group}
    games = list(dict.fromkeys(c["game"] for c in cells))
    raw = {g: {s: [c["raw"][s] for c in cells if c["game"] == g and s in c["raw"]] for s in setups()} for g in games}
    raw_means = {g: {s: float(np.mean(v)) if v else None for s, v in by_setup.items()} for g, by_setup in raw.items()}
    raw_sems = {g: {s: float(np.std(v, ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None for s, v in by_setup.items()}
                for g, by_setup in raw.items()}
    def against_reference(some: list[dict], s: str) -> dict[str, list[float]]:
        """Per game, like for like: set-up s's mean raw final return and the reference alone's
        on the cells s ran on."""
        ran = {g: [c for c in some if c["game"] == g and s in c["raw"]] for g in games}
        return {g: [float(np.mean([c["raw"][s] for c in on])), float(np.mean([c["raw"][f"{REFERENCE} alone"] for c in on]))]
                for g, on in ran.items() if on}

    at_least = {s: [g for g, (mine, ref) in against_reference(cells, s).items() if mine >= ref]
                for s in [*REPLAYED, *SHARED]}
    default_ahead = {name: against_reference(group, DEFAULT) for name, group in groups.items() if group}
    return {"iqm": iqm, "paired": paired, "default_paired_by_group": default_paired,
            "default_and_reference_raw_by_group": default_ahead, "raw_means": raw_means, "raw_sems": raw_sems,
            "at_least_the_reference_alone": at_least}


def markdown(result: dict, args: Args) -> str:
    games = list(result["raw_means"])
    seeds = {g: sorted(c["seed"] for c in result["cells"] if c["game"] == g) for g in games}
    lines = [f"Mean raw final return (the games that end in the last 5% of {args.total_timesteps:,} steps), per game "
             f"over its seeds (± standard error):", "",
             "| run | " + " | ".join(f"{g.split('/')[1][:-3]} ({len(seeds[g])})" for g in games) + " |",
             "|---|" + "---:|" * len(games)]
    for s in setups():
        cells = [f"{s} (the default)" if s == DEFAULT else s]
        for g in games:
            mean, sem, n = result["raw_means"][g][s], result["raw_sems"][g][s], sum(
                s in c["raw"] for c in result["cells"] if c["game"] == g)
            cells.append("–" if mean is None else f"{mean:.2f}" + (f" ± {sem:.2f}" if sem is not None else "")
                         + (f" ({n})" if n != len(seeds[g]) else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Normalised (per cell, 0 = the worst network alone, 1 = the best), IQM [95% interval] (cells):", "",
              "| run | " + " | ".join(result["iqm"]) + " |", "|---|" + "---:|" * len(result["iqm"])]
    for s in setups():
        lines.append(f"| {s} | " + " | ".join(f"{v[s]['iqm']:.2f} [{v[s]['ci'][0]:.2f}, {v[s]['ci'][1]:.2f}] "
                                               f"({v[s]['cells']})" if s in v else "–"
                                               for v in result["iqm"].values()) + " |")
    lines += ["", "Paired differences of normalised scores, mean [95% interval], higher on:", ""]
    lines += [f"- {name}: {p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}], {p['higher_on']} of {p['cells']} cells"
              for name, p in result["paired"].items()]
    lines += ["", f"The default's, by seed group (raw: the default against {REFERENCE} alone, mean final return):", ""]
    for group, by_game in result["default_and_reference_raw_by_group"].items():
        ahead = [g.split("/")[1][:-3] for g, (mine, ref) in by_game.items() if mine >= ref]
        lines.append(f"- {group}, raw: " + ", ".join(f"{g.split('/')[1][:-3]} {mine:.2f} against {ref:.2f}"
                                                     for g, (mine, ref) in by_game.items())
                     + f"; at least it on {len(ahead)} of {len(by_game)} games")
    lines += [f"- {group}, {name}: {p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}], {p['higher_on']} of "
              f"{p['cells']} cells" for group, by_name in result["default_paired_by_group"].items()
              for name, p in by_name.items()]
    walls = {s: np.mean([c["wall_time_s"][s] for c in result["cells"] if s in c["wall_time_s"]]) for s in RUN
             if any(s in c["wall_time_s"] for c in result["cells"])}
    lines += ["", "Mean wall time per run (s): " + ", ".join(f"{s} {w:.0f}" for s, w in walls.items())]
    return "\n".join(lines)


def curve(rounds: list[dict], grid_steps: np.ndarray, window: float) -> np.ndarray:
    """At each step of `grid_steps`, the mean return of the games that ended in the `window` steps
    before it (NaN where none did): a window in steps, not games, since a Freeway game lasts
    2,500 steps and a Breakout one a few dozen."""
    ends = np.array([r["global_step"] for r in rounds])
    returns = np.cumsum([0.0] + [r["episodic_return"] for r in rounds])
    done = np.searchsorted(ends, grid_steps, side="right")
    first = np.searchsorted(ends, grid_steps - window, side="right")
    count = done - first
    return np.where(count > 0, (returns[done] - returns[first]) / np.maximum(count, 1), np.nan)


def plot_curves(args: Args, result: dict, path: str) -> None:
    """One panel per game: each set-up's curve (`curve`, over the last 10% of the budget), its mean
    over the game's scored cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    games = list(result["raw_means"])
    grid_steps = np.linspace(0, args.total_timesteps, 101)[1:]
    fig, axes = plt.subplots(1, len(games), figsize=(3.2 * len(games), 3.0), squeeze=False)
    styles = {**{s: "--" for s in SOLO}, **{s: ":" for s in REPLAYED}, **{s: "-" for s in SHARED}}
    for ax, game in zip(axes[0], games):
        seeds = [c["seed"] for c in result["cells"] if c["game"] == game]
        for setup in setups():
            curves = []
            for seed in (k for k in seeds if setup not in RUN or os.path.exists(trace_file(args, setup, game, k))):
                if setup in RUN:
                    rounds = grid.read_run_trace(trace_file(args, setup, game, seed))[1]
                else:
                    solo = [grid.read_run_trace(trace_file(args, s, game, seed))[1] for s in SOLO]
                    rounds = grid.replay(REPLAYED[setup], solo, game, seed, args, build=build_dqn_selector)[0]
                curves.append(curve(rounds, grid_steps, 0.1 * args.total_timesteps))
            with warnings.catch_warnings():  # before a set-up's first game ends its curve is empty
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(curves, axis=0)
            ax.plot(grid_steps, mean, styles[setup], label=f"{setup} (the default)" if setup == DEFAULT else setup,
                    linewidth=1.2)
        ax.set_title(f"{game.split('/')[1][:-3]} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})", fontsize=9)
        ax.set_xlabel("steps", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("return, games of the last 10% of steps", fontsize=7)
    axes[0][-1].legend(fontsize=6, loc="best")
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(args: Args) -> None:
    unknown = [g for g in args.games if g not in GAMES]
    if unknown:
        sys.exit(f"error: unknown MinAtar game(s) {', '.join(unknown)}; valid: {', '.join(GAMES)}")
    not_real = [s for s in args.skip if s not in RUN or s in [*SOLO, DEFAULT]]
    if not_real:
        sys.exit(f"error: --skip takes {', '.join(repr(s) for s in RUN if s not in [*SOLO, DEFAULT])}, "
                 f"not {', '.join(repr(s) for s in not_real)}")
    if args.runs:
        # seed by seed, so that cells fill one after the other; within a seed the costliest
        # runs first, so that two at a time end together
        order = ["AdaQN rule", "shared memory, all train", "minatar_deep alone"]
        todo = sorted(((k, s, g) for k in args.seeds for g in args.games for s in RUN
                       if s not in args.skip and not os.path.exists(trace_file(args, s, g, k))),
                      key=lambda job: (args.seeds.index(job[0]), order.index(job[1]) if job[1] in order else len(order)))
        grid.run_jobs([run_job(args, s, g, k) for k, s, g in todo], args.jobs)
    result = score(args)
    if not result["cells"]:
        sys.exit("error: no cell has all its runs traced yet; make them with --runs")
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    if args.figure:
        plot_curves(args, result, args.figure)
    print(markdown(result, args))


if __name__ == "__main__":
    main(tyro.cli(Args))
