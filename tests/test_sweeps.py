"""The sweep scripts (job lists, local and SLURM backends) and plot_results.py,
end to end with real PPO runs on MuJoCo, real TensorBoard event files and, where
SLURM is installed (always in CI), a real single-node SLURM cluster."""

import csv
import glob
import itertools
import json
import os
import shlex
import re
import shutil
import signal
import socket
import subprocess
import sys
import time

import matplotlib.image
import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(REPO, "scripts")
PYTHON = sys.executable
IN_CI = os.environ.get("CI") == "true"

DQN_GAMES = ["BreakoutNoFrameskip-v4", "MsPacmanNoFrameskip-v4", "AsterixNoFrameskip-v4", "PongNoFrameskip-v4"]
MUJOCO_ENVS = ["Humanoid-v4", "HalfCheetah-v4", "Pusher-v5"]
PPO_RATES = ["1e-2", "1e-3", "1e-4", "1e-5", "1e-6"]
PPO_SELECTORS = ["d3rb", "ed2rb", "corral", "classic", "ucb", "exp3"]

# A tiny real sweep: Pusher-v5 episodes are 100 steps, so 1,024 steps give 10 rounds in a few seconds.
TINY = ["--envs", "Pusher-v5", "--selectors", "d3rb", "--learning-rates", "1e-3", "1e-4",
        "--total-timesteps", "1024", "--", "--num-steps", "256", "--num-minibatches", "4"]


def sweep(script, *args, cwd, env=None, timeout=300):
    return subprocess.run(["bash", os.path.join(SCRIPTS, script), "--python", PYTHON, *args],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def dry_run(script, *args, cwd):
    result = sweep(script, "--dry-run", *args, cwd=cwd)
    assert result.returncode == 0, result.stderr
    return [shlex.split(line) for line in result.stdout.splitlines()]


def flag(cmd, name):
    """The values after --name in a command line, up to the next flag."""
    i = cmd.index(name)
    values = list(itertools.takewhile(lambda v: not v.startswith("--"), cmd[i + 1:]))
    return values


def run_config(cmd):
    return (os.path.basename(cmd[1]), flag(cmd, "--env-id")[0], int(flag(cmd, "--seed")[0]),
            flag(cmd, "--selector")[0],
            tuple(flag(cmd, "--architectures") if "--architectures" in cmd else flag(cmd, "--learning-rates")))


# ---- the job lists -------------------------------------------------------------------------------

def test_dqn_sweep_is_the_paper_cross_product(tmp_path):
    jobs = dry_run("dqn_architecture_selection.sh", cwd=tmp_path)
    expected = set()
    for game, seed in itertools.product(DQN_GAMES, [1, 2, 3]):
        expected.add(("dqn_atari_modsel.py", game, seed, "d3rb", ("shallow", "nature", "tiny")))
        for arch in ["shallow", "nature", "tiny"]:
            expected.add(("dqn_atari_modsel.py", game, seed, "fixed", (arch,)))
    assert len(jobs) == len(expected) == 48
    assert {run_config(cmd) for cmd in jobs} == expected
    for cmd in jobs:
        assert cmd[0] == PYTHON
        assert flag(cmd, "--runs-dir") == [str(tmp_path / "runs" / "dqn_architecture_selection")]
        assert "--no-progress" in cmd and "--total-timesteps" not in cmd
        # the paper's independent agents; a solo run has one agent, whose memory is its own
        assert ("--no-share-replay" in cmd) == (flag(cmd, "--selector")[0] != "fixed")
    # Two runs started in the same second must not share a run folder.
    names = {(flag(c, "--env-id")[0], flag(c, "--exp-name")[0], flag(c, "--selector")[0], flag(c, "--seed")[0])
             for c in jobs}
    assert len(names) == len(jobs)
    # Each run's folder is fixed by its job name, so a requeued task or a re-run sweep finds it.
    run_names = [flag(c, "--run-name")[0] for c in jobs]
    assert len(set(run_names)) == len(jobs)
    assert "BreakoutNoFrameskip-v4-d3rb-seed1" in run_names and "PongNoFrameskip-v4-solo-tiny-seed3" in run_names
    assert all("--resume" not in c and "--preempt-grace" not in c for c in jobs)  # local: the runs' own default


def test_ppo_sweep_is_the_paper_cross_product(tmp_path):
    jobs = dry_run("ppo_step_size_selection.sh", cwd=tmp_path)
    expected = set()
    for env_id, seed in itertools.product(MUJOCO_ENVS, [1, 2, 3]):
        for selector in PPO_SELECTORS:
            expected.add(("ppo_mujoco_modsel.py", env_id, seed, selector, tuple(PPO_RATES)))
        for rate in PPO_RATES:
            expected.add(("ppo_mujoco_modsel.py", env_id, seed, "fixed", (rate,)))
    assert len(jobs) == len(expected) == 99
    assert {run_config(cmd) for cmd in jobs} == expected
    names = {(flag(c, "--env-id")[0], flag(c, "--exp-name")[0], flag(c, "--selector")[0], flag(c, "--seed")[0])
             for c in jobs}
    assert len(names) == len(jobs)


def test_self_model_sweep_runs_identical_copies_through_both_scripts(tmp_path):
    jobs = dry_run("self_model_selection.sh", cwd=tmp_path)
    expected = set()
    for seed in [1, 2, 3]:
        for game in DQN_GAMES:
            expected.add(("dqn_atari_modsel.py", game, seed, "d3rb", ("nature",) * 3))
            expected.add(("dqn_atari_modsel.py", game, seed, "fixed", ("nature",)))
        for env_id in MUJOCO_ENVS:
            expected.add(("ppo_mujoco_modsel.py", env_id, seed, "d3rb", ("3e-4",) * 5))
            expected.add(("ppo_mujoco_modsel.py", env_id, seed, "fixed", ("3e-4",)))
    assert len(jobs) == len(expected) == 42
    assert {run_config(cmd) for cmd in jobs} == expected
    for cmd in jobs:  # the paper's independent copies: no DQN copy learns from another's games
        dqn_selection = os.path.basename(cmd[1]) == "dqn_atari_modsel.py" and flag(cmd, "--selector")[0] != "fixed"
        assert ("--no-share-replay" in cmd) == dqn_selection


def test_overrides_and_pass_through(tmp_path):
    jobs = dry_run("ppo_step_size_selection.sh", "--envs", "HalfCheetah-v4", "Pusher-v5", "--seeds", "7",
                   "--selectors", "ucb", "exp3", "--learning-rates", "1e-3", "1e-4", "--total-timesteps", "5000",
                   "--runs-dir", "smoke", "--no-solo", "--", "--num-steps", "256", "--cuda", cwd=tmp_path)
    assert {run_config(cmd) for cmd in jobs} == {
        ("ppo_mujoco_modsel.py", env_id, 7, selector, ("1e-3", "1e-4"))
        for env_id in ["HalfCheetah-v4", "Pusher-v5"] for selector in ["ucb", "exp3"]}
    for cmd in jobs:
        assert flag(cmd, "--total-timesteps") == ["5000"]
        assert flag(cmd, "--runs-dir") == [str(tmp_path / "smoke")]
        assert cmd[-3:] == ["--num-steps", "256", "--cuda"]

    jobs = dry_run("self_model_selection.sh", "--envs", "PongNoFrameskip-v4", "HalfCheetah-v4", "--seeds", "1",
                   "--dqn-copies", "2", "--ppo-copies", "3", "--ppo-learning-rate", "1e-3", cwd=tmp_path)
    assert {run_config(cmd) for cmd in jobs} == {
        ("dqn_atari_modsel.py", "PongNoFrameskip-v4", 1, "d3rb", ("nature", "nature")),
        ("dqn_atari_modsel.py", "PongNoFrameskip-v4", 1, "fixed", ("nature",)),
        ("ppo_mujoco_modsel.py", "HalfCheetah-v4", 1, "d3rb", ("1e-3",) * 3),
        ("ppo_mujoco_modsel.py", "HalfCheetah-v4", 1, "fixed", ("1e-3",)),
    }

    jobs = dry_run("dqn_architecture_selection.sh", "--envs", "BreakoutNoFrameskip-v4", "--seeds", "1", "2",
                   "--architectures", "nature", "tiny", cwd=tmp_path)
    assert len(jobs) == 2 * (1 + 2)
    assert {run_config(c)[4] for c in jobs} == {("nature", "tiny"), ("nature",), ("tiny",)}


@pytest.mark.parametrize("script, args, message", [
    ("ppo_step_size_selection.sh", ["--bogus"], "unknown option '--bogus'"),
    ("ppo_step_size_selection.sh", ["--envs"], "--envs needs at least one value"),
    ("ppo_step_size_selection.sh", ["--seeds", "--dry-run"], "--seeds needs at least one value"),
    ("ppo_step_size_selection.sh", ["--selectors", "greedy"], "unknown selector 'greedy'"),
    ("ppo_step_size_selection.sh", ["--learning-rates", "fast"], "positive numbers"),
    ("ppo_step_size_selection.sh", ["--backend", "pbs"], "unknown backend 'pbs'"),
    ("ppo_step_size_selection.sh", ["-j", "0"], "positive integer"),
    ("dqn_architecture_selection.sh", ["--architectures", "resnet"], "unknown architecture 'resnet'"),
    ("self_model_selection.sh", ["--dqn-copies", "0"], "positive integer"),
    ("self_model_selection.sh", ["extra"], "unexpected argument 'extra'"),
    ("ppo_step_size_selection.sh", ["--signal-grace", "0"], "positive integer"),
    ("ppo_step_size_selection.sh", ["--signal-grace", "70000"], "at most 65535"),
    ("ppo_step_size_selection.sh", ["--backend", "slurm", "--time", "5", "--signal-grace", "300"],
     "--signal-grace 300 leaves no time to run within --time 5"),
    ("ppo_step_size_selection.sh", ["--", "--run-name", "x"], "'--run-name' cannot go after '--'"),
    ("ppo_step_size_selection.sh", ["--", "--resume=runs/x"], "'--resume' cannot go after '--'"),
])
def test_bad_options_give_one_line(tmp_path, script, args, message):
    result = sweep(script, *args, "--dry-run", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr


def test_help_lists_every_option(tmp_path):
    for script in ["dqn_architecture_selection.sh", "ppo_step_size_selection.sh", "self_model_selection.sh"]:
        result = sweep(script, "--help", cwd=tmp_path)
        assert result.returncode == 0
        for option in ["--envs", "--seeds", "--selectors", "--total-timesteps", "--runs-dir", "--dry-run",
                       "--backend", "--jobs", "--partition", "--time", "--cpus-per-task", "--mem", "--gres",
                       "--max-concurrent", "--signal-grace", "--wait"]:
            assert option in result.stdout, (script, option)
        assert "exits with status 75" in result.stdout and "incomplete-" in result.stdout


def test_slurm_dry_run_prints_the_batch_script_and_submits_nothing(tmp_path):
    result = sweep("ppo_step_size_selection.sh", "--dry-run", "--backend", "slurm", "--envs", "Pusher-v5",
                   "--seeds", "1", "--time", "02:00:00", "--cpus-per-task", "3", "--mem", "2G", "--partition", "gpu",
                   "--signal-grace", "240", "--log-dir", "logs", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    head, jobs = result.stdout.split(f"# ---- {tmp_path / 'logs'}/jobs.txt: array task i runs line i+1 ----\n")
    script = head.split("\n", 1)[1]
    assert script.startswith("#!/usr/bin/env bash\n")
    directives = [line for line in script.splitlines() if line.startswith("#SBATCH ")]
    assert directives == [
        "#SBATCH --job-name=ppo_step_size_selection", "#SBATCH --array=0-10%64",
        f'#SBATCH --output="{tmp_path / "logs"}/slurm-%A_%a.out"', "#SBATCH --open-mode=append",
        "#SBATCH --time=02:00:00", "#SBATCH --cpus-per-task=3", "#SBATCH --mem=2G", "#SBATCH --partition=gpu",
        "#SBATCH --signal=B:USR1@240", "#SBATCH --requeue"]
    # The run goes through the per-task step that resumes it, and only a USR1 (time limit) requeues.
    assert f"sweep_task={os.path.join(SCRIPTS, 'sweep_task.sh')}" in script
    assert 'bash "$sweep_task" "$run_dir" "$line"' in script and "--resume FOLDER" in script
    assert "trap 'usr1=1; pass_on USR1' USR1" in script and "trap 'term=1; pass_on TERM' TERM" in script
    assert script.count('scontrol requeue "$SLURM_JOB_ID"') == 1 and "if ((usr1 && !term))" in script
    assert subprocess.run(["bash", "-n"], input=script, text=True).returncode == 0
    # The job list stays plain commands, each naming its folder and given half the grace for its episode.
    commands = [shlex.split(line) for line in jobs.splitlines()]
    assert len(commands) == 11
    for cmd in commands:
        assert cmd[0] == PYTHON and flag(cmd, "--preempt-grace") == ["120"]
    assert flag(commands[0], "--run-name") == ["Pusher-v5-d3rb-seed1"]
    assert not (tmp_path / "logs").exists()


# ---- end to end, locally -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """d3rb over two rates plus each rate solo: 3 real runs, 2 at a time."""
    root = tmp_path_factory.mktemp("local_sweep")
    result = sweep("ppo_step_size_selection.sh", "--backend", "local", "-j", "2", "--seeds", "1",
                   "--runs-dir", "runs", "--log-dir", "logs", *TINY, cwd=root)
    assert result.returncode == 0, result.stdout + result.stderr
    return root, result


def summaries(runs_dir):
    return {path: json.load(open(path)) for path in glob.glob(os.path.join(runs_dir, "*", "summary.json"))}


def test_local_backend_runs_every_job_with_one_log_each(local_sweep):
    root, result = local_sweep
    runs = summaries(root / "runs")
    configs = sorted((s["args"]["seed"], s["selector"], tuple(s["args"]["learning_rates"])) for s in runs.values())
    assert configs == sorted([(1, "d3rb", (1e-3, 1e-4)), (1, "fixed", (1e-3,)), (1, "fixed", (1e-4,))])
    for summary in runs.values():
        assert summary["global_step"] == 1024 and summary["rounds"] == 10
    logs = sorted(os.listdir(root / "logs"))
    assert [name for name in logs if name.endswith(".log")] == [
        "000-Pusher-v5-d3rb-seed1.log", "001-Pusher-v5-solo-lr1e-3-seed1.log", "002-Pusher-v5-solo-lr1e-4-seed1.log"]
    assert result.stdout.count(" ok ") == 3
    assert sorted(os.listdir(root / "runs")) == [
        "Pusher-v5-d3rb-seed1", "Pusher-v5-solo-lr1e-3-seed1", "Pusher-v5-solo-lr1e-4-seed1"]
    for name in os.listdir(root / "runs"):
        assert not glob.glob(str(root / "runs" / name / "checkpoint*")), name  # a finished run drops its checkpoints
    assert "Traceback" not in (root / "logs" / "000-Pusher-v5-d3rb-seed1.log").read_text()


def test_local_backend_names_the_failed_runs(tmp_path):
    # Pusher-v4 cannot be made with mujoco >= 3, so that run fails fast with its own one-line error.
    result = sweep("ppo_step_size_selection.sh", "--envs", "Pusher-v4", "--seeds", "3", "--selectors", "d3rb", "--no-solo",
                   "--total-timesteps", "1000", "--log-dir", "logs", cwd=tmp_path)
    assert result.returncode == 1
    assert "1 of 1 runs failed: Pusher-v4-d3rb-seed3" in result.stderr
    log = (tmp_path / "logs" / "000-Pusher-v4-d3rb-seed3.log").read_text()
    assert "Pusher-v5" in log


def rounds_column(run_dir):
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        return [int(row["round"]) for row in csv.DictReader(f)]


def test_a_rerun_skips_finished_runs_and_moves_an_unfinished_folder_aside(local_sweep, tmp_path):
    root, _ = local_sweep
    shutil.copytree(root / "runs", tmp_path / "runs")
    before = {path: open(path).read() for path in glob.glob(str(tmp_path / "runs" / "*" / "summary.json"))}
    # A run killed before its first checkpoint leaves a folder with neither summary.json nor checkpoint.ckpt.
    unfinished = tmp_path / "runs" / "Pusher-v5-solo-lr1e-3-seed1"
    os.remove(unfinished / "summary.json")
    kept = sorted(os.listdir(unfinished))
    result = sweep("ppo_step_size_selection.sh", "--backend", "local", "-j", "2", "--seeds", "1",
                   "--runs-dir", "runs", "--log-dir", "logs", *TINY, cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count("finished before, skipped") == 2
    for path, text in before.items():
        if not path.startswith(str(unfinished)):
            assert open(path).read() == text, path  # not run again
    aside = glob.glob(str(unfinished) + ".incomplete-*")
    assert len(aside) == 1 and re.fullmatch(r".*\.incomplete-\d{8}-\d{6}", aside[0])
    assert sorted(os.listdir(aside[0])) == kept  # moved, not deleted
    assert json.load(open(unfinished / "summary.json"))["rounds"] == 10  # and run afresh
    assert rounds_column(unfinished) == list(range(1, 11))
    log = (tmp_path / "logs" / "001-Pusher-v5-solo-lr1e-3-seed1.log").read_text()
    assert log.startswith(f"sweep_task: {unfinished} has no checkpoint (stopped before its first one): moved it to ")
    assert "finished before" in (tmp_path / "logs" / "000-Pusher-v5-d3rb-seed1.log").read_text()


def wait_until(condition, what, timeout=180.0, alive=None):
    """Polls `condition`; fails after `timeout` s, or as soon as the process `alive` has ended."""
    deadline = time.monotonic() + timeout
    while not condition():
        if alive is not None and alive.poll() is not None:
            out, err = alive.communicate()
            raise AssertionError(f"the sweep ended (exit {alive.returncode}) while waiting for {what}: {out}{err}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def frozen_in_group(group: int) -> bool:
    """Whether a process of process group `group` is stopped (state T)."""
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            fields = open(stat).read().rpartition(")")[2].split()
        except OSError:  # ended meanwhile
            continue
        if fields[0] == "T" and int(fields[2]) == group:
            return True
    return False


def checkpoints_log(run_dir):
    path = os.path.join(run_dir, "checkpoints.log")
    return open(path).read() if os.path.exists(path) else ""


# 80 rounds of 100 steps, a checkpoint every 0.2 s: long enough to be stopped after a checkpoint.
STOPPABLE = ["--envs", "Pusher-v5", "--seeds", "1", "--selectors", "d3rb", "--learning-rates", "1e-3", "1e-4",
             "--no-solo", "--total-timesteps", "8000", "--runs-dir", "runs", "--log-dir", "logs",
             "--", "--num-steps", "256", "--num-minibatches", "4", "--checkpoint-every", "0.2"]


def test_ctrl_c_checkpoints_the_local_runs_and_a_rerun_resumes_them(tmp_path):
    run_dir = tmp_path / "runs" / "Pusher-v5-d3rb-seed1"
    args = ["bash", os.path.join(SCRIPTS, "ppo_step_size_selection.sh"), "--python", PYTHON, "--backend", "local",
            *STOPPABLE]
    # Ctrl-C as at a terminal, even when this test runs where SIGINT is ignored (a background job
    # of a non-interactive shell): bash cannot trap a signal that was ignored when it started.
    # The run freezes itself at step 3,000, after a checkpoint at every round before it, so that
    # the Ctrl-C finds it there however fast the machine is.
    first = subprocess.Popen([*args, "--checkpoint-every", "1e-9"], cwd=tmp_path, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True,
                             env={**os.environ, "MODSEL_SIGNAL_AT_STEP": "SIGSTOP@3000"},
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_until(lambda: frozen_in_group(first.pid), "the run to reach step 3,000", alive=first)
    os.killpg(first.pid, signal.SIGINT)  # as Ctrl-C does: to the sweep and every run
    os.killpg(first.pid, signal.SIGCONT)
    out, err = first.communicate(timeout=120)
    assert first.returncode == 130, out + err
    assert "run the same command again to continue" in err
    stopped = re.search(r"stopped by SIGTERM after round (\d+)", checkpoints_log(run_dir))
    assert stopped and (run_dir / "checkpoint.ckpt").exists(), checkpoints_log(run_dir)

    again = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "ok      Pusher-v5-d3rb-seed1" in again.stdout and "resumed)" in again.stdout
    assert f"resumed from checkpoint.ckpt: round {stopped.group(1)}," in checkpoints_log(run_dir)
    assert json.load(open(run_dir / "summary.json"))["rounds"] == 80
    assert rounds_column(run_dir) == list(range(1, 81))


def plot(runs_dir, out_dir, *args, cwd):
    return subprocess.run([PYTHON, os.path.join(SCRIPTS, "plot_results.py"), "--runs-dir", str(runs_dir),
                           "--out-dir", str(out_dir), *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def check_png(path):
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert height >= 300 and width >= 400, (path, image.shape)
    # A real plot has many colours, not a blank canvas.
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 50, path


def read_allocation(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_plots_and_allocation_table_from_real_runs(local_sweep, tmp_path):
    root, _ = local_sweep
    result = plot(root / "runs", tmp_path / "plots", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    for name in ["returns.png", "selection_d3rb.png"]:
        check_png(tmp_path / "plots" / name)

    rows = read_allocation(tmp_path / "plots" / "allocation_d3rb.csv")
    assert [row["env_id"] for row in rows] == ["Pusher-v5"]
    fractions = np.array([float(rows[0]["lr=0.001"]), float(rows[0]["lr=0.0001"])])
    assert abs(fractions.sum() - 1) < 1e-5
    check_allocation_matches_summaries(fractions, rows[0]["seeds"], root / "runs")

    table = (tmp_path / "plots" / "allocation.md").read_text()
    assert f"**{fractions.max():.2f}**" in table and "| Pusher-v5 |" in table
    assert "read 3 runs: 1 envs, 3 configurations" in result.stdout


def check_allocation_matches_summaries(fractions, seeds, runs_dir):
    d3rb = [s for s in summaries(runs_dir).values() if s["selector"] == "d3rb"]
    assert int(seeds) == len(d3rb)
    expected = np.mean([[a["fraction"] for a in s["agents"]] for s in d3rb], axis=0)
    np.testing.assert_allclose(fractions, expected, atol=1e-6)


def test_plot_skips_a_damaged_run_and_names_it(local_sweep, tmp_path):
    root, _ = local_sweep
    runs_dir = tmp_path / "runs"
    shutil.copytree(root / "runs", runs_dir)
    damaged = str(runs_dir / "Pusher-v5-solo-lr1e-4-seed1")
    event_file = glob.glob(os.path.join(damaged, "events.out.tfevents*"))[0]
    data = open(event_file, "rb").read()
    with open(event_file, "wb") as f:
        f.write(data[: len(data) // 3])
    result = plot(runs_dir, tmp_path / "plots", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"skipping {damaged}: damaged or incomplete event file" in result.stderr
    assert "read 2 runs: 1 envs, 2 configurations (d3rb, lr=0.001 (solo))" in result.stdout  # the others are used
    check_png(tmp_path / "plots" / "returns.png")


def test_plot_filters_by_selector_and_env(local_sweep, tmp_path):
    root, _ = local_sweep
    result = plot(root / "runs", tmp_path / "plots", "--selectors", "ucb", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert not glob.glob(str(tmp_path / "plots" / "allocation_*.csv"))  # only the solo curves are left
    result = plot(root / "runs", tmp_path / "plots2", "--envs", "Humanoid-v4", cwd=tmp_path)
    assert result.returncode == 2 and "no runs under" in result.stderr


def test_plot_with_no_runs_names_the_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    result = plot(tmp_path / "empty", tmp_path / "plots", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: no runs under {tmp_path / 'empty'} " \
        "(a run is a folder with summary.json and a TensorBoard event file)"
    assert "Traceback" not in result.stderr


# ---- end to end, on a real single-node SLURM cluster ---------------------------------------------

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def slurm_cluster(tmp_path_factory):
    cluster = [os.path.join(SCRIPTS, "slurm_cluster.sh")]
    missing = [c for c in ["sbatch", "squeue", "scontrol", "slurmctld", "slurmd", "munged"] if not shutil.which(c)]
    if missing and IN_CI:
        install = subprocess.run(cluster + ["install"], capture_output=True, text=True, timeout=600)
        assert install.returncode == 0, install.stdout + install.stderr
    elif missing:
        pytest.skip(f"SLURM is not installed ({', '.join(missing)} not found); "
                    "'scripts/slurm_cluster.sh install' installs it with apt (Debian/Ubuntu, root)")
    if os.geteuid() != 0 and not IN_CI:
        pytest.skip("starting slurmctld/slurmd/munged on this machine needs root")
    state = tmp_path_factory.mktemp("slurm")
    ports = ["--dir", str(state), "--ctld-port", str(free_port()), "--slurmd-port", str(free_port())]
    start = subprocess.run(cluster + ["start", *ports], capture_output=True, text=True, timeout=120)
    env = dict(os.environ, SLURM_CONF=str(state / "slurm.conf"))
    try:
        assert start.returncode == 0, start.stdout + start.stderr
        yield env
    finally:
        stop = subprocess.run(cluster + ["stop", *ports], capture_output=True, text=True, timeout=120)
        assert stop.returncode == 0, stop.stderr
        for daemon in ["slurmctld", "slurmd"]:
            assert not os.path.exists(state / f"{daemon}.pid")


def test_slurm_backend_runs_the_array_and_waits(slurm_cluster, tmp_path):
    result = sweep("ppo_step_size_selection.sh", "--backend", "slurm", "--wait", "--cpus-per-task", "1",
                   "--mem", "1G", "--time", "00:10:00", "--seeds", "1", "2", "--no-solo", "--runs-dir", "runs",
                   "--log-dir", "logs", *TINY, cwd=tmp_path, env=slurm_cluster)
    assert result.returncode == 0, result.stdout + result.stderr
    job_id = (tmp_path / "logs" / "job_id").read_text().strip()
    assert f"submitted array job {job_id}: 2 runs" in result.stdout
    assert f"job {job_id}: all 2 tasks completed" in result.stdout

    runs = summaries(tmp_path / "runs")
    assert sorted(s["args"]["seed"] for s in runs.values()) == [1, 2]
    for summary in runs.values():
        assert summary["selector"] == "d3rb" and summary["rounds"] == 10
        assert glob.glob(os.path.join(os.path.dirname(next(p for p, s in runs.items() if s is summary)),
                                      "events.out.tfevents*"))
    for task, seed in [(0, 1), (1, 2)]:
        log = (tmp_path / "logs" / f"00{task}-Pusher-v5-d3rb-seed{seed}.log").read_text()
        assert log.startswith(f"task {task} of job {job_id} on ")
        assert f"--seed {seed} " in log
        assert (tmp_path / "logs" / f"task-{task}.rc").read_text().strip() == "0"
    # The table averages the two seeds' own fractions.
    plotted = plot(tmp_path / "runs", tmp_path / "plots", cwd=tmp_path)
    assert plotted.returncode == 0, plotted.stderr
    rows = read_allocation(tmp_path / "plots" / "allocation_d3rb.csv")
    fractions = np.array([float(rows[0]["lr=0.001"]), float(rows[0]["lr=0.0001"])])
    assert len(rows) == 1 and abs(fractions.sum() - 1) < 1e-5
    check_allocation_matches_summaries(fractions, rows[0]["seeds"], tmp_path / "runs")
    # SLURM itself recorded both tasks as completed.
    show = subprocess.run(["scontrol", "-o", "show", "job", job_id], env=slurm_cluster, capture_output=True,
                          text=True)
    states = [part for line in show.stdout.splitlines() for part in line.split() if part.startswith("JobState=")]
    assert states == ["JobState=COMPLETED"] * 2, show.stdout


def test_slurm_backend_names_the_failed_tasks(slurm_cluster, tmp_path):
    result = sweep("ppo_step_size_selection.sh", "--backend", "slurm", "--wait", "--cpus-per-task", "1",
                   "--mem", "1G", "--envs", "Pusher-v5", "Pusher-v4", "--seeds", "1", "--selectors", "d3rb", "--no-solo",
                   "--total-timesteps", "1024", "--log-dir", "logs", "--", "--num-steps", "256",
                   "--num-minibatches", "4", cwd=tmp_path, env=slurm_cluster)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 of 2 tasks" in result.stderr
    assert "task 1 Pusher-v4-d3rb-seed1 (FAILED, exit 2:0)" in result.stderr
    assert "Pusher-v5-d3rb-seed1" not in result.stderr
    assert "Pusher-v5" in (tmp_path / "logs" / "001-Pusher-v4-d3rb-seed1.log").read_text()


def squeue_state(task, env):
    out = subprocess.run(["squeue", "-h", "-j", task, "-o", "%T"], env=env, capture_output=True, text=True)
    return out.stdout.strip()


def release_when_requeued(task, env, swept):
    """SLURM holds a requeued task back for its credential lifetime (EligibleTime about 121 s
    later, Reason=BeginTime); once it is pending, let it start now. Not in the same second as
    the requeue, though: slurmd refuses a launch whose credential is no newer than the old
    run's revocation ("Job credential revoked", and the task fails)."""
    wait_until(lambda: squeue_state(task, env) == "PENDING", f"{task} to be requeued", alive=swept)
    time.sleep(2)
    update = subprocess.run(["scontrol", "update", f"JobId={task}", "StartTime=now"], env=env,
                            capture_output=True, text=True)
    assert update.returncode == 0, update.stderr


def test_a_requeued_slurm_task_resumes_its_run(slurm_cluster, tmp_path):
    env = slurm_cluster
    run_dir = tmp_path / "runs" / "Pusher-v5-d3rb-seed1"
    args = ["bash", os.path.join(SCRIPTS, "ppo_step_size_selection.sh"), "--python", PYTHON, "--backend", "slurm",
            "--wait", "--cpus-per-task", "1", "--mem", "1G", "--time", "00:10:00", *STOPPABLE]
    swept = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    uninterrupted = None
    try:
        job_id_file = tmp_path / "logs" / "job_id"
        wait_until(lambda: job_id_file.exists() and job_id_file.read_text().strip(), "the submission", alive=swept)
        task = job_id_file.read_text().strip() + "_0"
        # The same command, uninterrupted, for comparison.
        reference = shlex.split((tmp_path / "logs" / "jobs.txt").read_text().splitlines()[0])
        reference[reference.index("--runs-dir") + 1] = str(tmp_path / "reference")
        uninterrupted = subprocess.Popen(reference, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                         text=True)

        # 1. The time limit is near: SLURM sends USR1 to the batch shell alone (B:), as scancel --batch does here.
        wait_until(lambda: (run_dir / "checkpoint.ckpt").exists(), "the first checkpoint", alive=swept)
        subprocess.run(["scancel", "--batch", "--signal=USR1", task], env=env, check=True)
        release_when_requeued(task, env, swept)
        # 2. Once it resumed and checkpointed again, an outside requeue: SLURM sends TERM to every process.
        wait_until(lambda: "checkpoint:" in checkpoints_log(run_dir).partition("resumed from")[2],
                   "a checkpoint after the resumption", alive=swept)
        subprocess.run(["scontrol", "requeue", task], env=env, check=True)
        release_when_requeued(task, env, swept)

        out, err = swept.communicate(timeout=300)
        assert swept.returncode == 0, out + err
        assert "all 1 tasks completed" in out
        show = subprocess.run(["scontrol", "-o", "show", "job", task], env=env, capture_output=True, text=True).stdout
        assert "JobState=COMPLETED" in show and "Restarts=2" in show, show

        notes = checkpoints_log(run_dir)
        assert "stopped by SIGUSR1 after round" in notes and "stopped by SIGTERM after round" in notes, notes
        resumed = [int(r) for r in re.findall(r"resumed from checkpoint\.ckpt: round (\d+),", notes)]
        assert len(resumed) == 2 and 0 < resumed[0] < resumed[1] < 80, notes  # went on, never started over
        log = (tmp_path / "logs" / "000-Pusher-v5-d3rb-seed1.log").read_text()
        assert log.count("requeueing task 0") == 1  # the task requeued itself once, after the USR1 only
        assert log.count("sweep_task: resuming") == 2 and ", restart 2: " in log
        assert json.load(open(run_dir / "summary.json"))["rounds"] == 80
        assert rounds_column(run_dir) == list(range(1, 81))  # one line per round, none repeated
        assert not glob.glob(str(tmp_path / "runs" / "*.incomplete-*"))

        ref_out, ref_err = uninterrupted.communicate(timeout=300)
        assert uninterrupted.returncode == 0, ref_err
        reference_dir = tmp_path / "reference" / "Pusher-v5-d3rb-seed1"
        assert (run_dir / "rounds.csv").read_text() == (reference_dir / "rounds.csv").read_text()
    finally:  # nothing outlives a failed test
        for proc in (swept, uninterrupted):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
