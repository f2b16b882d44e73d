"""At the edges: every failure one line (exit 2, nothing written), nothing a run wrote lost, no
flag silently ignored, and a verdict that says when the candidates had not trained. Real MuJoCo
and MinAtar runs with tiny budgets; faults are injected into what a stopped run wrote."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PPO = os.path.join(ROOT, "ppo_mujoco_modsel.py")
DQN = os.path.join(ROOT, "dqn_atari_modsel.py")
SCRIPTS = os.path.join(ROOT, "scripts")

import checkpoints  # noqa: E402

SMALL_PPO = ["--env-id", "Pusher-v5", "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2",
             "--no-cuda", "--no-progress"]


def run(command: list[str], cwd, env: dict | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    """`command` under this Python; `env` adds variables to the environment, or removes those set to None."""
    environment = {**os.environ, **(env or {})}
    environment = {key: value for key, value in environment.items() if value is not None}
    return subprocess.run([sys.executable, *command], capture_output=True, text=True, cwd=str(cwd), timeout=timeout,
                          env=environment)


def one_error_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def digest(folder) -> dict:
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in sorted(os.listdir(folder))
            if (folder / name).is_file()}


# ---------------------------------------------------------------------------------------
# failures that used to end in a traceback


@pytest.mark.parametrize("script", [PPO, DQN])
def test_a_runs_dir_that_cannot_hold_runs_is_one_line(tmp_path, script):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    for runs_dir, needle in [("/sys/runs", "no folder can be made in /sys"), (str(a_file), "is a file, not a folder"),
                             (str(a_file / "below"), "is a file, not a folder")]:
        proc = run([script, "--runs-dir", runs_dir, "--total-timesteps", "100"], tmp_path)
        one_error_line(proc, "--runs-dir", needle)
    assert sorted(os.listdir(tmp_path)) == ["a_file"]  # nothing written, MuJoCo's log included


def test_track_without_a_wandb_login_is_one_line_and_leaves_no_folder(tmp_path):
    env = {"HOME": str(tmp_path), "WANDB_MODE": None, "WANDB_API_KEY": None, "NETRC": str(tmp_path / "none")}
    proc = run([PPO, *SMALL_PPO, "--total-timesteps", "300", "--track", "--runs-dir", str(tmp_path / "runs"),
                "--run-name", "r"], tmp_path, env=env)
    one_error_line(proc, "--track needs a W&B login", "wandb login", "WANDB_MODE=offline")
    assert not (tmp_path / "runs").exists()
    again = run([PPO, *SMALL_PPO, "--total-timesteps", "300", "--runs-dir", str(tmp_path / "runs"), "--run-name", "r"],
                tmp_path, env=env)
    assert again.returncode == 0, again.stderr[-2000:]  # the name is free


@pytest.mark.parametrize("flags, needles", [
    (["--total-timesteps", "1e5"], ["--total-timesteps takes an integer, got '1e5'"]),
    (["--learning-rate", "fast"], ["--learning-rate takes a number, got 'fast'"]),
    (["--no-such-flag"], ["--no-such-flag"]),
    (["--batch-size", "64"], ["--batch-size"]),  # computed from --num-steps, not a flag
])
def test_a_command_line_tyro_cannot_read_is_one_line(tmp_path, flags, needles):
    one_error_line(run([PPO, *flags], tmp_path), *needles, "see --help")
    assert not os.listdir(tmp_path)


def test_an_atari_id_of_the_wrong_version_names_the_one_the_script_takes(tmp_path):
    line = one_error_line(run([DQN, "--env-id", "Breakout-v1", "--total-timesteps", "100"], tmp_path),
                          "use BreakoutNoFrameskip-v4")
    assert "Breakout-v4" not in line


# ---------------------------------------------------------------------------------------
# flags that did nothing


@pytest.mark.parametrize("script, flags, needles", [
    (PPO, ["--share-epochs", "1"], ["--share-epochs shapes --share-rollouts, which is off"]),
    (PPO, ["--share-correction", "behaviour", "--share-dual-clip", "4"],
     ["--share-correction, --share-dual-clip shape --share-rollouts"]),
    (PPO, ["--share-rollouts"], ["add --no-shared-policy"]),
    (DQN, ["--no-share-replay", "--train-agents", "acting"], ["drop --train-agents acting"]),
])
def test_a_flag_that_would_be_ignored_is_refused(tmp_path, script, flags, needles):
    one_error_line(run([script, "--total-timesteps", "100", *flags], tmp_path), *needles)
    assert not os.listdir(tmp_path)


def test_a_fixed_return_range_that_clips_the_returns_warns_once(tmp_path):
    proc = run([PPO, *SMALL_PPO, "--no-shared-policy", "--total-timesteps", "500", "--return-range", "0", "1",
                "--runs-dir", str(tmp_path)], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("warning: --return-range 0 1")]
    assert len(warnings) == 1 and "is outside it" in warnings[0]  # Pusher's returns are below 0


# ---------------------------------------------------------------------------------------
# what the run tells the user


def summary_of(runs_dir) -> dict:
    (run_dir,) = [p for p in runs_dir.iterdir() if p.is_dir()]
    return json.loads((run_dir / "summary.json").read_text())


def test_a_budget_too_small_to_learn_says_so(tmp_path):
    minatar = run([DQN, "--env-id", "MinAtar/Breakout-v1", "--total-timesteps", "3000", "--torch-threads", "1",
                   "--no-progress", "--runs-dir", str(tmp_path / "minatar")], tmp_path)
    assert minatar.returncode == 0, minatar.stderr[-2000:]
    certainty = summary_of(tmp_path / "minatar")["certainty"]
    assert certainty["verdict"].startswith("no informed recommendation") and "--learning-starts" in certainty["verdict"]
    assert certainty["separated"] is False and certainty["untrained"] == [0, 1, 2]
    ppo = run([PPO, *SMALL_PPO, "--total-timesteps", "200", "--runs-dir", str(tmp_path / "ppo")], tmp_path)
    assert ppo.returncode == 0, ppo.stderr[-2000:]
    verdict = summary_of(tmp_path / "ppo")["certainty"]["verdict"]
    assert verdict.startswith("no recommendation: no round finished within --total-timesteps 200")


def test_one_candidate_is_not_said_to_be_separated_from_others(tmp_path):
    proc = run([PPO, *SMALL_PPO, "--learning-rates", "1e-3", "--total-timesteps", "1200", "--runs-dir", str(tmp_path)],
               tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = summary_of(tmp_path)
    certainty = summary["certainty"]
    assert certainty["verdict"] == "one candidate: there is no other to separate it from"
    assert "normalised to [0, 1]" in certainty["scale"]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    assert [e.step for e in acc.Scalars("selector/separated")] == [summary["global_step"]]  # as every tag


# ---------------------------------------------------------------------------------------
# faults in what a stopped run wrote


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """A PPO run of independent agents stopped by SIGTERM at step 2,000 after a checkpoint at
    every round, with its model files from a finished twin for the evaluation cases."""
    folder = tmp_path_factory.mktemp("stopped")
    command = [PPO, *SMALL_PPO, "--no-shared-policy", "--learning-rates", "1e-3", "1e-4", "--total-timesteps", "4000",
               "--runs-dir", str(folder), "--run-name", "run", "--checkpoint-every", "1e-9"]
    proc = run(command, folder, env={checkpoints.SIGNAL_AT_STEP_VARIABLE: "SIGTERM@2000"})
    assert proc.returncode == checkpoints.RESUMABLE_EXIT, proc.stderr[-2000:]
    assert (folder / "run" / checkpoints.PREVIOUS_NAME).exists()
    return folder / "run"


def copy_of(stopped, tmp_path):
    shutil.copytree(stopped, tmp_path / "run")
    return tmp_path / "run"


def resume(run_dir) -> subprocess.CompletedProcess:
    return run([PPO, "--resume", str(run_dir), "--no-progress"], run_dir.parent)


@pytest.mark.parametrize("damage", ["cut", "merged", "missing", "header"])
def test_resume_refuses_a_rounds_log_that_is_not_the_checkpoints(stopped, tmp_path, damage):
    run_dir = copy_of(stopped, tmp_path)
    log = run_dir / "rounds.csv"
    text = log.read_text()
    if damage == "cut":
        log.write_text(text[:300])
    elif damage == "merged":  # a line lost its end
        lines = text.splitlines(keepends=True)
        log.write_text("".join(lines[:3]) + lines[3].rstrip("\n") + "".join(lines[4:]))
    elif damage == "missing":
        log.unlink()
    else:
        log.write_text(text.replace("round,", "rnd,", 1))
    before = digest(run_dir)
    line = one_error_line(resume(run_dir), "rounds.csv", "not the one its checkpoint describes", "nothing was changed")
    assert "start the run again" in line
    assert digest(run_dir) == before


def test_resume_keeps_the_rounds_played_after_the_checkpoint_out_and_goes_on(stopped, tmp_path):
    run_dir = copy_of(stopped, tmp_path)
    meta = checkpoints.read_meta(str(run_dir / checkpoints.CHECKPOINT_NAME))
    with open(run_dir / "rounds.csv", "a") as f:  # a round the checkpoint does not describe, cut short
        f.write(f"{meta['round'] + 1},999999,0,-1.0")
    proc = resume(run_dir)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rounds = (run_dir / "rounds.csv").read_text().splitlines()[1:]
    assert [int(line.split(",")[0]) for line in rounds] == list(range(1, len(rounds) + 1))
    assert "999999" not in "".join(rounds)


@pytest.mark.parametrize("damage", ["flipped", "both", "only"])
def test_a_damaged_checkpoint_names_the_way_on(stopped, tmp_path, damage):
    run_dir = copy_of(stopped, tmp_path)
    path, previous = run_dir / checkpoints.CHECKPOINT_NAME, run_dir / checkpoints.PREVIOUS_NAME

    def flip(file):
        data = bytearray(file.read_bytes())
        data[len(data) // 3] ^= 0xFF  # inside an array: its checksum fails, the table still reads
        file.unlink()  # the pair shares its bytes (a hard link): write a copy
        file.write_bytes(bytes(data))

    if damage in ("flipped", "both", "only"):
        flip(path)
    if damage == "both":
        flip(previous)
    if damage == "only":
        previous.unlink()
    before = digest(run_dir)
    line = one_error_line(resume(run_dir), "nothing was changed")
    if damage == "flipped":
        assert f"is intact: to resume from it, mv {previous} {path}" in line
    elif damage == "both":
        assert "is damaged too" in line and "cannot be resumed" in line
    else:
        assert "no earlier checkpoint" in line and "cannot be resumed" in line
    assert digest(run_dir) == before
    if damage == "flipped":  # the way it names works
        os.replace(previous, path)
        proc = resume(run_dir)
        assert proc.returncode == 0, proc.stderr[-2000:]


def test_resume_refuses_a_runs_dir_or_name_of_another_folder(stopped, tmp_path):
    run_dir = copy_of(stopped, tmp_path)
    before = digest(run_dir)
    one_error_line(run([PPO, "--resume", str(run_dir), "--runs-dir", str(tmp_path / "elsewhere")], tmp_path),
                   "names another folder; drop --runs-dir")
    one_error_line(run([PPO, "--resume", str(run_dir), "--run-name", "other"], tmp_path),
                   "names another folder; drop --run-name")
    assert digest(run_dir) == before and not (tmp_path / "elsewhere").exists()


# ---------------------------------------------------------------------------------------
# evaluations and plots of a finished run


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    folder = tmp_path_factory.mktemp("finished")
    proc = run([PPO, *SMALL_PPO, "--no-shared-policy", "--learning-rates", "1e-3", "1e-4", "--total-timesteps", "1200",
                "--selector", "round_robin", "--save-model", "--eval-episodes", "2", "--runs-dir", str(folder),
                "--run-name", "run"], folder)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return folder / "run"


def test_every_evaluation_is_kept_under_its_agent_and_settings(finished, tmp_path):
    run_dir = copy_of(finished, tmp_path)
    recommended = json.loads((run_dir / "eval.json").read_text())
    other = 1 - recommended["agent"]
    for flags in (["--agent", str(other)], ["--agent", str(other), "--stochastic"], ["--seed", "7"]):
        proc = run([os.path.join(SCRIPTS, "evaluate.py"), str(run_dir), "--eval-episodes", "2", *flags], tmp_path)
        assert proc.returncode == 0, proc.stderr[-2000:]
        if flags[0] == "--agent":
            assert json.loads((run_dir / "eval.json").read_text()) == recommended  # the recommended one's stays
    kept = sorted(os.listdir(run_dir / "evals"))
    assert len(kept) == 4, kept  # the run's own, and the three above
    assert f"eval_agent{other}_sampled_seed" in " ".join(kept)
    assert json.loads((run_dir / "eval.json").read_text())["seed"] == 7  # the recommended agent's newest
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tags = [tag for tag in acc.Tags()["scalars"] if tag.startswith("eval/")]
    assert len(tags) == 5 and all(len(acc.Scalars(tag)) == 2 for tag in tags), tags  # no two mixed


@pytest.mark.parametrize("damage", ["summary", "rounds"])
def test_plotting_a_run_with_a_damaged_file_is_one_line(finished, tmp_path, damage):
    run_dir = copy_of(finished, tmp_path)
    name = "summary.json" if damage == "summary" else "rounds.csv"
    (run_dir / name).write_text((run_dir / name).read_text()[:40])
    proc = run([os.path.join(SCRIPTS, "plot_results.py"), "--run", str(run_dir), "--out", str(tmp_path / "x.png")],
               tmp_path)
    one_error_line(proc, f"unreadable {name}")
    assert not (tmp_path / "x.png").exists()


def test_the_plot_counts_seeds_not_runs(finished, tmp_path):
    runs = tmp_path / "runs"
    for k in range(3):  # three runs of one seed
        shutil.copytree(finished, runs / f"run{k}")
    proc = run([os.path.join(SCRIPTS, "plot_results.py"), "--runs-dir", str(runs), "--out-dir", str(tmp_path / "out")],
               tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import plot_results

    loaded = [plot_results.load_run(str(runs / f"run{k}")) for k in range(3)]
    assert plot_results.how_many(loaded) == "3 runs, 1 seed"
    assert plot_results.how_many(loaded[:1]) == "1 seed"


def test_the_signal_hook_refuses_a_spec_it_cannot_read():
    with pytest.raises(checkpoints.CheckpointError, match="expected SIGNAL@STEP"):
        checkpoints.SignalAtStep("SIGKILL")
    assert checkpoints.SignalAtStep("sigterm@5").signal_number == signal.SIGTERM


# ---------------------------------------------------------------------------------------
# a finished run taken on to a larger budget


def test_a_finished_run_goes_on_to_a_larger_budget_as_if_started_with_it(tmp_path):
    """Round robin over two constant step sizes makes choices that do not depend on the budget:
    1,500 steps taken on to 3,000 is then the 3,000-step run, round for round and point for point."""
    from test_checkpoints import assert_same_run

    common = [PPO, *SMALL_PPO, "--no-shared-policy", "--learning-rates", "1e-3", "1e-4", "--selector", "round_robin",
              "--runs-dir", str(tmp_path)]
    first = run([*common, "--total-timesteps", "1500", "--run-name", "extended", "--keep-checkpoint", "--save-model"],
                tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    run_dir = tmp_path / "extended"
    before = (run_dir / "summary.json").read_text()
    rounds_before = (run_dir / "rounds.csv").read_text()
    assert (run_dir / checkpoints.CHECKPOINT_NAME).exists() and not (run_dir / checkpoints.PREVIOUS_NAME).exists()
    for flags, needle in [([], "give --total-timesteps larger than that"),
                          (["--total-timesteps", "1000"], "give --total-timesteps larger than that")]:
        one_error_line(run([PPO, "--resume", str(run_dir), *flags], tmp_path), "that run finished its 1,500 steps",
                       needle)
    went_on = run([PPO, "--resume", str(run_dir), "--total-timesteps", "3000", "--no-progress"], tmp_path)
    assert went_on.returncode == 0, went_on.stderr[-2000:]
    assert "the finished run goes on to --total-timesteps 3,000" in went_on.stderr
    aside = run_dir / "finished_1500"  # nothing the finished run wrote is lost
    assert (aside / "summary.json").read_text() == before and (aside / "rounds.csv").read_text() == rounds_before
    assert (aside / "recommended_agent.cleanrl_model").exists()
    reference = run([*common, "--total-timesteps", "3000", "--run-name", "reference"], tmp_path)
    assert reference.returncode == 0, reference.stderr[-2000:]
    shutil.rmtree(aside)  # the reference has no such folder; the rest must be the same run
    for name in ("recommended_agent.cleanrl_model", "modsel.cleanrl_model"):
        (run_dir / name).unlink(missing_ok=True)
    assert_same_run(run_dir, tmp_path / "reference")


def test_a_finished_run_without_its_checkpoint_says_how_it_could_have_gone_on(tmp_path):
    proc = run([PPO, *SMALL_PPO, "--total-timesteps", "1500", "--runs-dir", str(tmp_path), "--run-name", "done"],
               tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    one_error_line(run([PPO, "--resume", str(tmp_path / "done"), "--total-timesteps", "3000"], tmp_path),
                   "kept no checkpoint", "--keep-checkpoint")


def test_the_help_says_which_clock_each_dqn_schedule_runs_on():
    import dataclasses

    import dqn_atari_modsel as dqn_script
    import command_line

    helps = {}
    for cls in (dqn_script.Args, command_line.SelectionArgs):
        source = open(sys.modules[cls.__module__].__file__).read()
        for field in dataclasses.fields(cls):
            head = f"    {field.name}:"
            if head in source:
                after = source[source.index(head):].split('"""')
                helps[field.name] = after[1] if len(after) > 1 else ""
    for name in ("target_network_frequency", "exploration_fraction", "train_frequency"):
        assert "own steps)" not in helps[name] and "the run's steps with" in helps[name], name
    assert "the shared memory" in helps["buffer_size"] and "each agent's own with --no-share-replay" in helps["buffer_size"]
    for name in ("selector_schedule", "selector_horizon"):
        assert "trend_halving" in helps[name], name
