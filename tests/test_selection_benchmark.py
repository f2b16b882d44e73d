"""scripts/selection_benchmark.py --quick end to end: real Pusher-v5 solo runs, the exact replay of
every selector set-up checked against real selector runs, and the scored table."""

import gzip
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "selection_benchmark.py")


def test_quick_benchmark_replays_exactly_and_scores(tmp_path, capsys, monkeypatch):
    runs, report = tmp_path / "runs", tmp_path / "report"
    cmd = [sys.executable, SCRIPT, "--quick", "--runs-dir", str(runs), "--out-dir", str(report),
           "--verify", "default", "the default command", "--bootstrap", "200"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    # a set-up over the five rates and one over solo runs of another task (CleanRL's default and
    # KL-adaptive, traced as the alternatives task's agents 0 and 1) both replay their real run
    assert "verify default: real run" in proc.stdout and "verify the default command: real run" in proc.stdout
    assert proc.stdout.count(": identical") == 2
    assert "DIFFERENT" not in proc.stdout
    result = json.loads((report / "results.json").read_text())
    assert len(result["cells"]) == 2  # Pusher-v5, seeds 1 and 2
    names = [row["setup"] for row in result["summary"]]
    assert names == ["round_robin", "successive_halving", "successive_halving (rounds)", "ucb", "d3rb (paper)",
                     "d3rb_budget (default until 2026-12-15)", "default", "early stop", "CleanRL default alone",
                     "KL-adaptive alone", "the default command", "the default command, early stop",
                     "the default command, round robin",
                     "the default command, safe", "the default command, eta 9"]  # not "all seven": quick has 3 rates
    labels = ["lr=0.01", "lr=0.001", "lr=0.0001"]
    for row in result["summary"]:  # the bad case and how sure the runs say they are
        assert row["worst_env"] == "Pusher-v5" and 0.0 <= row["below_half"] <= 1.0
        assert 0.0 <= row["separated_share"] <= 1.0 and row["judged_cells"] == 2
        # the best solo agent counts as not ruled out exactly when it is the recommendation or a contender
        kept = []
        for c in result["cells"]:
            run = c["runs"][row["setup"]]
            best = labels[c["best_solo"]]
            kept.append(best in run["candidates"]
                        and run["candidates"].index(best) in (run["recommended"], *run["contenders"]))
        assert row["best_not_ruled_out"] == pytest.approx(np.mean(kept))
        # each set-up against the default, cell by cell on the same solo runs
        gaps = [c["runs"]["default"]["score"] - c["runs"][row["setup"]]["score"] for c in result["cells"]]
        paired = row["default_minus"]
        assert paired["mean"] == pytest.approx(np.mean(gaps)) and paired["cells"] == 2
        assert paired["default_higher"] == sum(g > 0 for g in gaps)
        assert min(gaps) - 1e-9 <= paired["ci"][0] <= paired["ci"][1] <= max(gaps) + 1e-9
    for cell in result["cells"]:
        solo = cell["solo_final"]
        assert len(solo) == 3 and cell["best_solo"] == int(np.argmax(solo))
        assert set(cell["pool_final"]) == {"cleanrl_default", "kl_adaptive"}
        for name, run in cell["runs"].items():
            assert abs(sum(run["share"]) - 1.0) < 1e-9
            assert 0 <= run["recommended"] < len(run["candidates"])
            if name.endswith("alone"):  # one solo run, scored on the three rates' scale
                assert run["final_return"] == cell["pool_final"][run["candidates"][0]]
            # a run's final return is a mix of the solo agents' episodes, never far outside their range
            assert -1.0 < run["score"] < 2.0
            assert isinstance(run["separated"], bool) and run["recommended"] not in run["contenders"]
    # the real selector run records its recommendation in summary.json, as the replay does
    real_dir = runs / "Pusher-v5" / "seed1" / "verify" / "default"
    (summary_path,) = list(real_dir.glob("*/summary.json"))
    summary = json.loads(summary_path.read_text())
    assert summary["recommended_agent"] == result["cells"][0]["runs"]["default"]["recommended"]
    assert "surviving agent" in summary["recommended_by"] and "last 10 episodes" in summary["recommended_by"]
    table = (report / "results.md").read_text()
    assert "| default |" in table and "IQM" in table and "default minus this, paired" in table
    # quick's seeds 1 and 2 are both in the first group: nothing is confirmed, so no set-up meets it all
    targets = result["targets"]
    assert targets["pick"] in names and targets["meet_all"] == []
    assert "Against the single runs a user would make instead" in table and "Mean raw final return per env" in table
    assert all(e["seeds 1-3"]["cells"] == 2 and e["seeds 4-5"]["cells"] == 0 for e in targets["setups"])
    assert targets["alone"] == ["CleanRL default alone", "KL-adaptive alone"]
    assert (report / "selection_benchmark.png").stat().st_size > 10_000

    # The calls below run in this process (each subprocess would pay torch's import again).
    import checkpoints
    import selection_benchmark as bench

    def call(argv: list[str]) -> str:
        """selection_benchmark's main on these flags; what it printed."""
        capsys.readouterr()
        bench.main(tyro.cli(bench.Args, args=argv))
        return capsys.readouterr().out

    flags = cmd[2:]
    monkeypatch.chdir(tmp_path)
    # a second call finds the solo runs done and only re-scores them
    assert "run(s), 2 at a time" not in call(flags)

    # a solo run killed part-way (as when its machine is taken away) is resumed by the next call
    # from its checkpoint, and its trace comes out as the unbroken run's
    trace_file = runs / "traces" / "step_size" / "Pusher-v5" / "seed1" / "solo0.csv.gz"
    unbroken = bench.read_trace(str(trace_file))
    trace_file.unlink()
    parent = runs / "Pusher-v5" / "seed1" / "solo0"
    shutil.rmtree(parent)
    parent.mkdir()
    solo = bench.solo_command(bench.apply_quick(bench.Args(quick=True, runs_dir=str(runs))), "Pusher-v5", 1, 0)
    # killed at a chosen step, with a checkpoint at every round boundary before it
    killed = subprocess.run([*solo, "--checkpoint-every", "1e-9"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, cwd=parent, env={**os.environ, checkpoints.SIGNAL_AT_STEP_VARIABLE: "SIGKILL@600"})
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    (stopped,) = list(parent.glob("*/checkpoint.ckpt"))
    assert not (stopped.parent / "summary.json").exists()
    # --status runs nothing and says where the grid stands (a run whose rounds.csv has not moved
    # for 5 minutes counts as stopped, not running)
    old = time.time() - 600
    os.utime(stopped.parent / "rounds.csv", (old, old))
    status = call([*flags, "--status"]).splitlines()
    step = checkpoints.read_meta(str(stopped))["global_step"]
    assert f"  Pusher-v5 seed 1: stopped at {step:,} | traced | traced" in status
    assert status[-2] == "5 of 6 solo runs done, 0 running, 1 stopped part-way (a run without --status resumes them), 0 not started"
    # seed 1's cell waits on its stopped run; quick's seeds 1 and 2 are both in the first group
    assert status[-1] == "cells with every solo run traced: 1 of 2 on seeds 1-3, 0 of 0 on seeds 4-5"
    assert not (stopped.parent / "summary.json").exists()
    out = call(flags)
    assert "1 run(s), 2 at a time" in out and "seed 1 solo lr=0.01 (resumed): ok" in out
    assert "resumed from" in (stopped.parent / "checkpoints.log").read_text()
    assert bench.read_trace(str(trace_file)) == unbroken

    # the traces alone (what the repository keeps) score the same as the run folders
    trace = bench.read_trace(str(runs / "traces" / "step_size" / "Pusher-v5" / "seed2" / "solo1.csv.gz"))
    (rounds_path,) = list((runs / "Pusher-v5" / "seed2" / "solo1").glob("*/rounds.csv"))
    assert trace == [{**r, "agent": -1} for r in bench.read_rounds(str(rounds_path.parent))]
    for solo_dir in (runs / "Pusher-v5").glob("seed*/solo*"):
        shutil.rmtree(solo_dir)
    only_traces = [*flags[:flags.index("--verify")], "--skip-runs", "--out-dir", str(tmp_path / "report2"),
                   "--traces-dir", str(runs / "traces"), "--bootstrap", "200"]
    call(only_traces)
    rescored = json.loads((tmp_path / "report2" / "results.json").read_text())
    assert rescored["cells"] == result["cells"]

    # a cell whose traces are gone can come from an earlier results.json (--with-cells)
    for path in (runs / "traces" / "step_size" / "Pusher-v5" / "seed2").glob("*.csv.gz"):
        path.unlink()
    call([*flags[:flags.index("--out-dir")], "--skip-runs", "--traces-dir", str(runs / "traces"),
          "--out-dir", str(tmp_path / "report3"), "--bootstrap", "200", "--with-cells", str(report / "results.json")])
    merged_result = json.loads((tmp_path / "report3" / "results.json").read_text())
    merged = merged_result["cells"]
    # a cell from an earlier results.json keeps its old verdict and is not counted in the verdict's figures
    assert {row["judged_cells"] for row in merged_result["summary"]} == {1}
    assert "keep the verdict of the rule they were scored with" in (tmp_path / "report3" / "results.md").read_text()
    assert [c.get("from") for c in merged] == [None, "results.json"]
    assert [{k: v for k, v in c.items() if k != "from"} for c in merged] == result["cells"]
    # the file says which default its "default" scores belong to; one scored under another default is refused
    assert result["default_settings"]["selector"] == "trend_halving" and result["default_settings"]["eta"] == 3
    other_default = tmp_path / "other_default.json"
    other_default.write_text(json.dumps({**result, "default_settings": {**result["default_settings"], "eta": 2}}))
    with pytest.raises(SystemExit) as refused:
        call([*flags[:flags.index("--out-dir")], "--skip-runs", "--traces-dir", str(runs / "traces"),
              "--out-dir", str(tmp_path / "report4"), "--bootstrap", "200", "--with-cells", str(other_default)])
    assert "scored \"default\" as" in str(refused.value.code) and "'eta': 2" in str(refused.value.code)
    assert not (tmp_path / "report4").exists()

    # a trace made with other settings is refused with one line, not mixed into the score
    trace_path = runs / "traces" / "step_size" / "Pusher-v5" / "seed1" / "solo0.csv.gz"
    header, rest = gzip.decompress(trace_path.read_bytes()).decode().split("\n", 1)
    settings = json.loads(header[2:])
    assert settings["total_timesteps"] == 3000 and len(settings["agents"]) == 3
    trace_path.write_bytes(gzip.compress(("# " + json.dumps({**settings, "total_timesteps": 7000}) + "\n" + rest).encode()))
    with pytest.raises(SystemExit) as refused:
        call(only_traces)
    assert "not this benchmark's" in str(refused.value.code)


def test_sharing_benchmark_refuses_bad_input_in_one_line(tmp_path):
    script = os.path.join(ROOT, "scripts", "sharing_benchmark.py")
    for flags, expected in [(["--setups", "sharing"], "unknown --setups 'sharing' for --algo ppo; valid: "
                                                      "'default + --share-rollouts, dual clip'"),
                            (["--algo", "a2c"], "unknown --algo 'a2c'; valid: ppo, dqn"),
                            (["--envs", "Walker2d-v4"], "Walker2d-v4 is held out")]:
        proc = subprocess.run([sys.executable, script, "--runs-dir", str(tmp_path / "runs"), *flags],
                              capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert proc.returncode != 0 and expected in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "runs").exists()  # refused before anything is made


@pytest.mark.parametrize("flags, expected", [
    (["--algo", "ppo", "--envs", "HalfCheetah-v4", "Pusher-v4"], "Pusher-v4 needs mujoco<3"),
    (["--algo", "dqn", "--envs", "BreakoutNoFrameskip-v4", "Pong-v4"], "Pong-v4 skips frames itself"),
])
def test_sharing_benchmark_checks_every_env_before_any_run_starts(tmp_path, flags, expected):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "sharing_benchmark.py"),
                           "--runs-dir", str(tmp_path / "runs"), *flags], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    # the ALE's own banner aside, the one line is the run script's check
    lines = [line for line in proc.stderr.splitlines() if not line.startswith(("A.L.E", "[Powered"))]
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], proc.stderr
    assert not (tmp_path / "runs").exists()


def test_own_curve_is_the_running_mean_against_own_steps():
    import sharing_benchmark

    steps, smooth = sharing_benchmark.own_curve([(10, 1.0), (20, 3.0), (5, 5.0), (5, 11.0)], window=2)
    assert steps.tolist() == [10, 30, 35, 40]
    assert smooth.tolist() == pytest.approx([1.0, 2.0, 4.0, 8.0])


def test_dqn_run_curves_draw_one_panel_per_game_and_seed(tmp_path):
    import sharing_benchmark

    def run(name, returns):
        path = tmp_path / name
        path.mkdir()
        with open(path / "rounds.csv", "w") as f:
            f.write("round,global_step,agent,episodic_return,episodic_length,normalized_return\n")
            f.writelines(f"{i},{100 * (i + 1)},{i % 3},{r},100,0.5\n" for i, r in enumerate(returns))
        return str(path)

    runs = [("Breakout", 1, "default + --share-replay, all", run("a", [1.0, 2.0, 4.0])),
            ("Breakout", 1, "nature alone", run("b", [0.0, 3.0])),
            ("Breakout", 2, "nature alone", run("c", [5.0]))]
    out = tmp_path / "run_curves.png"
    sharing_benchmark.plot_run_curves(runs, str(out))
    with open(out, "rb") as f:
        header = f.read(24)
    assert header[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(header[16:20], "big") == round(2 * 5.6 * 110)  # two panels side by side
    assert sharing_benchmark.trailing_mean(np.array([1.0, 2.0, 4.0]), window=2).tolist() == [1.0, 1.5, 3.0]
    sharing_benchmark.plot_run_curves([], str(tmp_path / "none.png"))
    assert not (tmp_path / "none.png").exists()


def test_dqn_table_gives_what_the_memories_hold_and_what_they_allocated(tmp_path):
    import sharing_benchmark

    with open(tmp_path / "rounds.csv", "w") as f:
        f.write("round,global_step,agent,episodic_return,episodic_length,normalized_return\n0,100,0,2.0,100,0.1\n")
    summary = {"recommended_label": "nature", "replay_transitions": [100_000, 32_460], "bytes_per_transition": 7072,
               "replay_bytes": [736_101_376, 477_396_992], "replay_memories": 2, "sps": 150.0,
               "agent_updates": [10, 20], "eval": {"mean": 1.0, "std": 0.5}}
    with open(tmp_path / "summary.json", "w") as f:
        json.dump(summary, f)
    cell = sharing_benchmark.dqn_cell(None, "Breakout", 1, "independent (--no-share-replay)", str(tmp_path))
    assert cell["replay_held_bytes"] == 132_460 * 7072
    table = sharing_benchmark.markdown([cell], {}, sharing_benchmark.Args(algo="dqn"))
    assert "| 893 / 1157 MiB (2) |" in table.splitlines()[-1]


def test_dqn_cells_are_scored_against_the_best_solo_architecture_of_their_game_and_seed():
    import sharing_benchmark

    def cell(env, seed, setup, last10):
        return {"env": env, "seed": seed, "setup": setup, "last10": last10}

    cells = [cell("Breakout", 1, "default + --share-replay, all", 30.0), cell("Breakout", 1, "nature alone", 40.0),
             cell("Breakout", 1, "tiny alone", 2.0), cell("Breakout", 2, "default + --share-replay, all", 12.0),
             cell("Pong", 1, "independent (--no-share-replay)", 5.0), cell("Pong", 1, "tiny alone", 0.0)]
    sharing_benchmark.against_best_solo(cells)
    assert [c["best_solo_last10"] for c in cells] == [40.0, 40.0, 40.0, None, 0.0, 0.0]
    assert cells[0]["vs_best_solo"] == pytest.approx(0.75) and cells[1]["vs_best_solo"] == 1.0
    assert cells[2]["vs_best_solo"] == pytest.approx(0.05)
    # seed 2 has no solo run yet, and a best solo of 0 gives no ratio: neither is scored
    assert cells[3]["vs_best_solo"] is None and cells[4]["vs_best_solo"] is None
    table = sharing_benchmark.markdown([{**c, "last50": c["last10"], "games": 1, "eval_mean": None, "eval_std": None,
                                         "recommended": "nature", "replay_bytes": 2**20, "replay_held_bytes": 2**20,
                                         "replay_memories": 1,
                                         "sps": 10.0, "updates": [1]} for c in cells], {},
                                       sharing_benchmark.Args(algo="dqn"))
    assert "| 0.75 |" in table and "– (no solo run yet)" in table
    assert "at or above 1.0 on 0 of 1 scored cell(s), with the 95% interval's lower end at or above 1.0 on 0" in table


def test_dqn_cells_of_an_earlier_results_file_fill_in_the_runs_not_made_again(tmp_path):
    import sharing_benchmark

    def cell(seed, setup, games, env="Asterix"):
        return {"env": env, "seed": seed, "setup": setup, "last10": float(np.mean(games[-10:])),
                "last50": float(np.mean(games)), "last_games": games, "best_solo_last10": 99.0, "vs_best_solo": 9.0}

    earlier = tmp_path / "earlier.json"
    with open(earlier, "w") as f:
        json.dump({"cells": [cell(1, "default + --share-replay, all", [20.0] * 10),
                             cell(1, "nature alone", [40.0] * 10), cell(1, "tiny alone", [1.0] * 10),
                             cell(3, "nature alone", [5.0] * 10), cell(1, "nature alone", [7.0] * 10, env="Pong")],
                   "args": {"algo": "dqn"}}, f)
    args = sharing_benchmark.Args(algo="dqn", envs=["Asterix"], seeds=[1, 2], earlier=[str(earlier)])
    found = sharing_benchmark.read_earlier_cells(args)
    assert [(c["seed"], c["setup"]) for c in found] == [(1, "default + --share-replay, all"), (1, "nature alone"),
                                                        (1, "tiny alone")]  # seed 3 and Pong are not asked for
    assert all("vs_best_solo" not in c and "best_solo_last10" not in c for c in found)
    # a run made now stands before the earlier one of the same set-up; the order is the set-ups' own
    now = [cell(1, "tiny alone", [60.0] * 10), cell(1, "shallow alone", [30.0] * 10)]
    for c in now:
        del c["best_solo_last10"], c["vs_best_solo"]
    cells = sharing_benchmark.with_earlier_cells(now, found)
    assert [c["setup"] for c in cells] == ["default + --share-replay, all", "nature alone", "shallow alone",
                                           "tiny alone"]
    assert cells[-1]["last10"] == 60.0
    sharing_benchmark.against_best_solo(cells)
    assert cells[0]["vs_best_solo"] == pytest.approx(20.0 / 60.0)  # the best alone is now the new tiny run


@pytest.mark.parametrize("algo, content", [
    ("dqn", "not json"),
    ("dqn", '{"cells": [{"env": "Asterix", "seed": 1}]}'),  # no args: not this script's file
    ("dqn", '{"cells": [{"env": "Asterix", "seed": 1}], "args": {"algo": "dqn"}}'),  # cells without their games
    ("dqn", '{"cells": [], "args": {"algo": "ppo"}}'),  # a PPO file
    ("ppo", '{"cells": [], "args": {"algo": "dqn"}}'),  # PPO's cells come from the traces
])
def test_sharing_benchmark_refuses_an_earlier_file_it_cannot_use_in_one_line(tmp_path, algo, content):
    earlier = tmp_path / "earlier.json"
    earlier.write_text(content)
    env_id = "AsterixNoFrameskip-v4" if algo == "dqn" else "Hopper-v4"
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "sharing_benchmark.py"), "--algo", algo,
                           "--envs", env_id, "--runs-dir", str(tmp_path / "runs"), "--earlier",
                           str(earlier)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    lines = [line for line in proc.stderr.splitlines() if not line.startswith(("A.L.E", "[Powered"))]
    assert proc.returncode != 0 and len(lines) == 1 and lines[0].startswith("error: --earlier "), proc.stderr
    assert not (tmp_path / "runs").exists()


def test_dqn_score_interval_resamples_both_runs_games():
    import sharing_benchmark

    def cell(setup, games):
        return {"env": "Breakout", "seed": 1, "setup": setup, "last_games": games, "last10": float(np.mean(games[-10:])),
                "last50": float(np.mean(games))}

    rng = np.random.default_rng(3)
    shared = cell("default + --share-replay, all", list(rng.normal(30.0, 3.0, size=50)))
    alone = cell("nature alone", list(rng.normal(20.0, 3.0, size=50)))
    flat = cell("default + --share-replay, acting", [20.0] * 50)
    sharing_benchmark.against_best_solo([shared, alone, flat])
    low, high = shared["vs_best_solo_ci"]
    assert 1.0 < low < shared["vs_best_solo"] < high < 2.0  # 30 against 20, games spread 3
    assert shared["vs_best_solo_50"] == pytest.approx(shared["last50"] / alone["last50"])
    # a run of constant games still has an interval, from the solo run's spread alone
    assert flat["vs_best_solo_ci"][0] < flat["vs_best_solo"] < flat["vs_best_solo_ci"][1]
    assert alone["vs_best_solo_ci"] is None and alone["vs_best_solo"] == alone["vs_best_solo_50"] == 1.0  # itself
    # a solo run that could resample to a mean of 0 gives no interval
    assert sharing_benchmark.ratio_interval([1.0, 2.0], [0.0, 3.0]) is None
    table = sharing_benchmark.markdown([{**c, "games": 50, "eval_mean": None, "eval_std": None, "recommended": "nature",
                                         "replay_bytes": 1, "replay_held_bytes": 1, "replay_memories": 1, "sps": 1.0,
                                         "updates": [1]} for c in (shared, alone)], {}, sharing_benchmark.Args(algo="dqn"))
    assert f"| {shared['vs_best_solo']:.2f} [{low:.2f}, {high:.2f}] | {shared['vs_best_solo_50']:.2f} |" in table
    assert "at or above 1.0 on 1 of 1 scored cell(s), with the 95% interval's lower end at or above 1.0 on 1" in table


def test_sharing_summary_pairs_each_cell_with_its_unshared_run():
    import sharing_benchmark

    def cell(env, seed, setup, score, unshared):
        return {"env": env, "seed": seed, "setup": setup, "score": score, "unshared_score": unshared}

    cells = [cell("A", 1, "x", 0.9, 0.5), cell("A", 2, "x", 0.7, 0.6), cell("B", 1, "x", 0.2, 0.8),
             cell("B", 2, "x", 0.4, 0.4), cell("A", 1, "y", 0.1, 0.5)]
    summary = sharing_benchmark.summarise(cells, reps=500)
    assert list(summary) == ["x", "y"]
    x = summary["x"]
    assert x["cells"] == 4 and x["cells_higher"] == 2  # a tie is not higher
    assert x["iqm"] == pytest.approx(0.55) and x["iqm_default"] == pytest.approx(0.55)  # middle two of four
    assert x["mean_difference"] == pytest.approx((0.4 + 0.1 - 0.6 + 0.0) / 4)
    low, high = x["mean_difference_ci"]
    # resampling within each env: the lowest mean takes B's -0.6 twice and A's 0.1 twice
    assert low >= (0.1 - 0.6) / 2 - 1e-9 and high <= (0.4 + 0.0) / 2 + 1e-9 and low < x["mean_difference"] < high
    assert summary["y"]["cells"] == 1 and summary["y"]["mean_difference_ci"] == pytest.approx((-0.4, -0.4))


def test_sharing_benchmark_help_names_every_setup(capsys):
    import sharing_benchmark

    with pytest.raises(SystemExit):
        tyro.cli(sharing_benchmark.Args, args=["--help"])
    text = " ".join(capsys.readouterr().out.replace("│", " ").split())
    for name in [*sharing_benchmark.PPO_SETUPS, *sharing_benchmark.DQN_SETUPS]:
        assert f"'{name}'" in text, name
        # and each can be given to --setups (a name that starts with "--" would be read as a flag)
        assert tyro.cli(sharing_benchmark.Args, args=["--setups", name]).setups == [name]


@pytest.mark.parametrize("algo, budget", [("ppo", 1_000_000), ("dqn", 200_000)])
def test_sharing_benchmark_budget_defaults_to_each_algos_setup(tmp_path, algo, budget, capsys):
    import sharing_benchmark

    envs = ["BreakoutNoFrameskip-v4"] if algo == "dqn" else ["Hopper-v4"]
    args = tyro.cli(sharing_benchmark.Args, args=["--algo", algo, "--envs", *envs, "--skip-runs", "--runs-dir",
                                                 str(tmp_path / "runs"), "--out-dir", str(tmp_path / "report")])
    sharing_benchmark.main(args)
    written = json.loads((tmp_path / "report" / "results.json").read_text())
    assert written["args"]["total_timesteps"] == budget and written["cells"] == []


def test_set_ups_are_held_against_the_single_runs_by_seed_group():
    import selection_benchmark as bench

    # per set-up, scores on (env A seeds 1 2 3 4, env B seeds 1 2 5); raw return = 1000 x score
    scores = {"CleanRL default alone": [0.9] * 7, "KL-adaptive alone": [0.8] * 7,
              "safe": [0.95] * 7,                                # above both single runs everywhere
              "fast": [1.0, 1.0, 1.0, 0.3, 0.4, 1.0, 0.3],       # best on seeds 1-3, poor on seeds 4-5
              "round_robin": [0.2] * 7, "d3rb (paper)": [0.5] * 7}
    flags = {"CleanRL default alone": ["--candidates", "cleanrl_default", "--selector", "fixed"],
             "KL-adaptive alone": ["--candidates", "kl_adaptive", "--selector", "fixed"],
             "round_robin": ["--selector", "round_robin"]}
    keys = [("A", 1), ("A", 2), ("A", 3), ("A", 4), ("B", 1), ("B", 2), ("B", 5)]
    size = {"CleanRL default alone": 1, "KL-adaptive alone": 1}
    cells = [{"env": env, "seed": seed, "runs": {name: {"score": s[k], "final_return": 1000 * s[k],
                                                         "share": [1.0 / size.get(name, 3)] * size.get(name, 3)}
                                                  for name, s in scores.items()}}
             for k, (env, seed) in enumerate(keys)]
    rows = [{"setup": name, "iqm": bench.iqm(s),
             "worst_env": min("AB", key=lambda e, s=s: np.mean([v for (env, _), v in zip(keys, s) if env == e])),
             "worst_env_mean": min(np.mean(s[:4]), np.mean(s[4:]))} for name, s in scores.items()]
    result = {"cells": cells, "setups": {name: flags.get(name, []) for name in scores}}
    targets = bench.against_targets(result, rows)
    by_name = {e["setup"]: e for e in targets["setups"]}
    assert by_name["fast"]["seeds 1-3"] == {"cells": 5, "iqm": pytest.approx(1.0), "below_half": 1}
    assert by_name["fast"]["seeds 4-5"]["cells"] == 2 and by_name["fast"]["seeds 4-5"]["below_half"] == 2
    assert "IQM below CleanRL default alone on seeds 4-5" in by_name["fast"]["missed"]
    assert "IQM below CleanRL default alone on seeds 1-3" not in by_name["fast"]["missed"]
    assert by_name["fast"]["raw_wins"] == 0 and by_name["safe"]["raw_wins"] == 2 == by_name["safe"]["raw_envs"]
    assert "raw return at least the better single run's on only 0 of 2 envs" in by_name["fast"]["missed"]
    assert by_name["safe"]["missed"] == [] and targets["meet_all"] == ["safe"]
    assert "A below 0.6" in by_name["round_robin"]["missed"]
    # the pick: the selecting set-up furthest above the better single run on its worse seed group
    assert by_name["safe"]["gap_to_better_alone"] == pytest.approx(0.05)
    assert not by_name["round_robin"]["selects"] and not by_name["CleanRL default alone"]["selects"]
    assert targets["pick"] == "safe"
    assert "| safe | 0.95 (0 of 5) | 0.95 (0 of 2) | 2 of 2 |" in "\n".join(bench.targets_markdown(targets))
    # another task's cells join both seed groups
    other = [{"env": "A", "seed": 1, "runs": {n: {"score": 0.1 if n == "safe" else 0.9} for n in scores}},
             {"env": "B", "seed": 4, "runs": {n: {"score": 0.1 if n == "safe" else 0.9} for n in scores}}]
    both = bench.against_targets(result, rows, other)
    assert both["other_task_cells"] == 2
    assert {e["setup"]: e["seeds 1-3"]["cells"] for e in both["setups"]}["safe"] == 6
    assert "IQM below CleanRL default alone on seeds 4-5" in {e["setup"]: e for e in both["setups"]}["safe"]["missed"]


def test_targets_with_refuses_this_tasks_file_and_a_bad_path_in_one_line(tmp_path):
    same_task = tmp_path / "results.json"
    same_task.write_text(json.dumps({"cells": [], "args": {"task": "step_size"}}))
    for flag, path, expected in [("--targets-with", tmp_path / "none.json", "cannot read it as a results.json"),
                                 ("--targets-with", same_task, "is this task's (step_size)"),
                                 ("--with-cells", tmp_path / "none.json", "--with-cells")]:
        proc = subprocess.run([sys.executable, SCRIPT, "--skip-runs", "--runs-dir", str(tmp_path / "runs"),
                               "--traces-dir", str(tmp_path / "traces"), "--out-dir", str(tmp_path / "out"),
                               flag, str(path)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert proc.returncode != 0 and expected in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()
