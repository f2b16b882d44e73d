"""Checkpoints, --resume and preemption signals (checkpoints.py and both scripts).

The file format is tested in-process. The continuation tests run the real scripts on real
MuJoCo and ALE in subprocesses: a run is killed from outside (SIGKILL at a random moment
after its first checkpoint, or SIGTERM) and resumed, and its rounds, TensorBoard scalars and
summary.json must equal those of the same command run without interruption.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import checkpoints  # noqa: E402
from command_line import ConfigurationError  # noqa: E402

torch = pytest.importorskip("torch")
ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")

# Budgets long enough that a signal sent within 1.5 s of a checkpoint lands before the end on a fast machine.
PPO = [os.path.join(ROOT, "ppo_mujoco_modsel.py"), "--env-id", "Pusher-v5", "--total-timesteps", "20000",
       "--learning-rates", "1e-2", "1e-3", "1e-4", "--num-steps", "256", "--num-minibatches", "4",
       "--update-epochs", "2"]
# Two tiny-network agents that start learning after 60 of their own steps, with a replay memory
# that wraps around, so that the optimizer and the replay memory both carry over.
DQN = [os.path.join(ROOT, "dqn_atari_modsel.py"), "--total-timesteps", "700", "--architectures", "tiny", "tiny",
       "--buffer-size", "300", "--learning-starts", "60", "--batch-size", "8", "--target-network-frequency", "40",
       "--torch-threads", "1"]
QUIET = ["--no-progress", "--no-cuda", "--checkpoint-every", "0.2"]
TIMES = ("wall_time_s", "sps", "checkpoint_seconds", "gradient_step_ms")


# ---------------------------------------------------------------------------------------
# the file format


def test_round_trip_keeps_every_value_and_writes_large_arrays_raw(tmp_path):
    frames = np.random.default_rng(0).integers(0, 255, size=(300, 84, 84), dtype=np.uint8)
    gen = np.random.default_rng(5)
    state = {"frames": frames, "w": torch.arange(6.0).reshape(2, 3), "count": 7, "rng": gen.bit_generator.state,
             "nested": [{"x": np.float64(1.5)}, (1, "a")], "none": None}
    size, _ = checkpoints.save_checkpoint(str(tmp_path), state, {"round": 3, "global_step": 10})
    loaded, meta = checkpoints.load_checkpoint(str(tmp_path / checkpoints.CHECKPOINT_NAME))
    assert meta == {"round": 3, "global_step": 10}
    np.testing.assert_array_equal(loaded["frames"], frames)
    assert loaded["frames"].flags.writeable
    assert torch.equal(loaded["w"], state["w"])
    assert loaded["count"] == 7 and loaded["nested"] == [{"x": 1.5}, (1, "a")] and loaded["none"] is None
    restored = np.random.default_rng()
    restored.bit_generator.state = loaded["rng"]
    np.testing.assert_array_equal(restored.random(3), np.random.default_rng(5).random(3))
    # The frames travel as raw bytes: the file is about their size, not a pickle's multiple of it.
    assert frames.nbytes < size < frames.nbytes + 20_000


def test_a_second_checkpoint_keeps_the_first_as_previous(tmp_path):
    for r in (1, 2):
        checkpoints.save_checkpoint(str(tmp_path), {"r": r}, {"round": r, "global_step": 100 * r})
    assert checkpoints.read_meta(str(tmp_path / checkpoints.CHECKPOINT_NAME))["round"] == 2
    assert checkpoints.load_checkpoint(str(tmp_path / checkpoints.PREVIOUS_NAME))[0] == {"r": 1}
    assert sorted(os.listdir(tmp_path)) == [checkpoints.CHECKPOINT_NAME, checkpoints.PREVIOUS_NAME]


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty", "version"])
def test_a_damaged_checkpoint_is_named_not_loaded(tmp_path, monkeypatch, damage):
    big = np.arange(200_000, dtype=np.int64)
    if damage == "version":
        monkeypatch.setattr(checkpoints, "FORMAT_VERSION", 0)
    checkpoints.save_checkpoint(str(tmp_path), {"big": big}, {"round": 1, "global_step": 5, "commit": "abc123"})
    monkeypatch.undo()
    path = str(tmp_path / checkpoints.CHECKPOINT_NAME)
    data = bytearray(open(path, "rb").read())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        data[len(data) // 2] ^= 0xFF
    elif damage == "empty":
        data = bytearray()
    open(path, "wb").write(data)
    expected = {"truncate": "cut short", "flip": "checksum", "empty": "too short", "version": "version 0"}[damage]
    with pytest.raises(checkpoints.CheckpointError, match=expected):
        checkpoints.load_checkpoint(path)
    if damage == "version":
        with pytest.raises(checkpoints.CheckpointError, match="abc123"):
            checkpoints.read_meta(path)


WRITER = """
import sys, numpy as np
import checkpoints
frames = np.zeros(60_000_000, np.uint8)
r = 0
while True:
    r += 1
    frames[:] = r % 251
    checkpoints.save_checkpoint({folder!r}, {{"frames": frames, "r": r}}, {{"round": r, "global_step": r}})
    print(r, flush=True)
"""


def test_a_kill_while_writing_leaves_a_whole_checkpoint(tmp_path):
    """A process that writes 60 MB checkpoints back to back is killed at a random moment
    after its first: the checkpoint file there is whole, whichever write was cut."""
    proc = subprocess.Popen([sys.executable, "-c", WRITER.format(root=ROOT, folder=str(tmp_path))],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "1"
    time.sleep(random.uniform(0.0, 1.0))
    proc.kill()
    proc.wait()
    state, meta = checkpoints.load_checkpoint(str(tmp_path / checkpoints.CHECKPOINT_NAME))
    assert state["r"] == meta["round"] >= 1
    assert state["frames"][0] == state["frames"][-1] == state["r"] % 251


# ---------------------------------------------------------------------------------------
# the scripts: exact continuation


# A checkpoint at every round boundary (any round takes longer than this), so that a run frozen at
# a chosen step has the checkpoint of the round before it, however fast the machine is.
EVERY_ROUND = ("--checkpoint-every", "1e-9")


def start(command: list[str], runs_dir, run_name: str, *extra: str, stop_at: int | None = None) -> subprocess.Popen:
    """The command in a process of its own; with `stop_at`, it freezes itself (SIGSTOP) at the
    first check at or past that global step and writes a checkpoint at every round boundary."""
    env = dict(os.environ)
    if stop_at is not None:
        env[checkpoints.SIGNAL_AT_STEP_VARIABLE] = f"SIGSTOP@{stop_at}"
        extra = (*EVERY_ROUND, *extra)
    return subprocess.Popen([sys.executable, *command, "--runs-dir", str(runs_dir), "--run-name", run_name, *QUIET,
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(runs_dir),
                            env=env)


def wait_until_frozen(proc: subprocess.Popen) -> None:
    """Until a run started with `stop_at` has stopped itself there; fails if it ended first."""
    _, status = os.waitpid(proc.pid, os.WUNTRACED)  # reports the stop without reaping the process
    if not os.WIFSTOPPED(status):
        proc.returncode = os.waitstatus_to_exitcode(status)
        raise AssertionError(f"the run ended (exit {proc.returncode}) before the step it was to stop at: "
                             f"{proc.stderr.read()[-2000:]}")


def signal_frozen(proc: subprocess.Popen, number: int) -> None:
    """`number` to a frozen run, which then goes on to handle it."""
    proc.send_signal(number)
    proc.send_signal(signal.SIGCONT)


def resume(command: list[str], run_dir, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, command[0], "--resume", str(run_dir), *QUIET, *extra],
                          capture_output=True, text=True, timeout=600, cwd=os.path.dirname(str(run_dir)))


def wait_for_checkpoint(run_dir, proc: subprocess.Popen, min_step: int = 0, timeout: float = 300,
                        poll: float = 0.02) -> dict:
    """The meta of the first checkpoint at or past `min_step` (the run must still be going),
    looked for every `poll` seconds."""
    path = os.path.join(str(run_dir), checkpoints.CHECKPOINT_NAME)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the run ended before its checkpoint: {proc.communicate()[1][-2000:]}"
        if os.path.exists(path):
            meta = checkpoints.read_meta(path)
            if meta["global_step"] >= min_step:
                return meta
        time.sleep(poll)
    raise AssertionError("no checkpoint in time")


def finished(proc: subprocess.Popen) -> None:
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]


def record(run_dir) -> dict:
    """Everything a run leaves that must not depend on an interruption."""
    with open(os.path.join(str(run_dir), "summary.json")) as f:
        summary = json.load(f)
    for key in TIMES:
        summary.pop(key, None)  # gradient_step_ms: DQN only
    for agent in summary["agents"]:
        agent.pop("seconds"), agent.pop("sps")
    for key in checkpoints.HARMLESS_ON_RESUME:  # where and how it ran, not what it computed
        summary["args"].pop(key, None)  # --torch-threads: the torch scripts' only
    with open(os.path.join(str(run_dir), "rounds.csv")) as f:
        rounds = f.read()
    acc = ea.EventAccumulator(str(run_dir), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    scalars = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]
               if tag != "charts/SPS"}
    return {"summary": summary, "rounds": rounds, "scalars": scalars}


def assert_same_run(resumed, reference) -> None:
    a, b = record(resumed), record(reference)
    assert a["rounds"] == b["rounds"]  # every choice and every episodic return
    assert a["scalars"].keys() == b["scalars"].keys()
    for tag in b["scalars"]:
        assert a["scalars"][tag] == b["scalars"][tag], tag  # no point lost, repeated or out of order
    assert a["summary"] == b["summary"]


def kill_resume_and_compare(command: list[str], tmp_path, killed: subprocess.Popen,
                            reference: subprocess.Popen) -> None:
    """SIGKILL the frozen run in tmp_path/killed, resume it, and require the uninterrupted
    reference's run."""
    killed.kill()  # SIGKILL, from outside the process
    killed.communicate()
    result = resume(command, tmp_path / "killed")
    assert result.returncode == 0, result.stderr[-3000:]
    finished(reference)
    assert_same_run(tmp_path / "killed", tmp_path / "reference")


# DQN's default shares one replay memory that every agent trains on (saved once in the
# checkpoint); the paper's independent agents keep one each; PPO agents that also update on
# each other's rollouts
DQN_OWN = DQN + ["--no-share-replay"]
PPO_SHARED = PPO + ["--no-shared-policy", "--share-rollouts", "--share-from", "better"]
# MinAtar: the default candidates (one shared memory), and AdaQN's rule on it
MINATAR = [os.path.join(ROOT, "dqn_atari_modsel.py"), "--env-id", "MinAtar/Breakout-v1", "--total-timesteps", "4000",
           "--learning-starts", "300", "--buffer-size", "2000", "--batch-size", "8", "--target-network-frequency",
           "150", "--torch-threads", "1"]
MINATAR_ADAQN = MINATAR + ["--shared-target"]


# Plain PPO after SIGKILL: test_a_killed_run_with_a_retired_agent_resumes_exactly below (and after
# SIGTERM, test_a_sigterm_stopped_run_resumes_exactly).
@pytest.mark.parametrize("algo", ["dqn", "dqn_own", "ppo_shared", "minatar", "minatar_adaqn"])
def test_a_killed_run_resumes_exactly(tmp_path, algo):
    # DQN: past both agents' learning start
    command, min_step = {"dqn": (DQN, 250), "dqn_own": (DQN_OWN, 250), "ppo_shared": (PPO_SHARED, 2000),
                         "minatar": (MINATAR, 1200), "minatar_adaqn": (MINATAR_ADAQN, 1200)}[algo]
    reference = start(command, tmp_path, "reference")
    killed = start(command, tmp_path, "killed", stop_at=min_step)
    wait_until_frozen(killed)
    killed.kill()  # SIGKILL, from outside the process
    killed.communicate()
    meta = checkpoints.read_meta(str(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME))
    if algo == "dqn":  # the shared memory is saved once, not with every agent
        state, _ = checkpoints.load_checkpoint(str(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME))
        assert state["sharing"]["replay"]["head"] == meta["global_step"]
        assert all("replay" not in agent and "replay_rng" in agent for agent in state["agents"])
    result = resume(command, tmp_path / "killed")
    assert result.returncode == 0, result.stderr[-3000:]
    finished(reference)
    log = (tmp_path / "killed" / "checkpoints.log").read_text()
    assert f"resumed from checkpoint.ckpt: round {meta['round']}," in log
    assert_same_run(tmp_path / "killed", tmp_path / "reference")
    assert not os.path.exists(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME)  # a finished run keeps none


@pytest.fixture(scope="module")
def stopped_ppo_run(tmp_path_factory):
    """A PPO run stopped by SIGTERM (exit 75), and the same command run through, side by side."""
    folder = tmp_path_factory.mktemp("sigterm")
    reference = start(PPO, folder, "reference")
    stopped = start(PPO, folder, "stopped", stop_at=7000)
    wait_until_frozen(stopped)
    signal_frozen(stopped, signal.SIGTERM)
    _, err = stopped.communicate(timeout=300)
    finished(reference)
    return folder, stopped.returncode, err


def test_sigterm_checkpoints_and_exits_75(stopped_ppo_run):
    folder, returncode, err = stopped_ppo_run
    assert returncode == checkpoints.RESUMABLE_EXIT == 75
    assert "stopped by SIGTERM" in err and f"--resume {folder / 'stopped'}" in err
    meta = checkpoints.read_meta(str(folder / "stopped" / checkpoints.CHECKPOINT_NAME))
    rounds = (folder / "stopped" / "rounds.csv").read_text().splitlines()
    assert len(rounds) == 1 + meta["round"]  # the checkpoint is the last round played, nothing after it


def files_digest(folder) -> dict:
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in sorted(os.listdir(folder))}


@pytest.mark.parametrize("flags, message", [
    (["--seed", "2"], "--seed would change it (recorded 1, given 2)"),
    (["--learning-rates", "1e-3"], "--learning-rates would change it"),
    (["--agents", "learning_rate=1e-3"], "--agents would change it"),
    (["--total-timesteps", "9000"], "--total-timesteps would change it"),
    (["--selector", "ucb"], "--selector would change it"),
    (["--env-id", "Hopper-v4"], "--env-id would change it"),
])
def test_resume_refuses_flags_that_change_the_experiment(stopped_ppo_run, flags, message, capsys):
    import ppo_mujoco_modsel

    folder, _, _ = stopped_ppo_run
    before = files_digest(folder / "stopped")
    with pytest.raises(ConfigurationError) as refused:  # the library raises; the command line prints it
        ppo_mujoco_modsel.parse_args(["--resume", str(folder / "stopped"), *flags])
    err = str(refused.value)
    assert err.startswith("--resume continues the run as it was started")
    assert message in err and "--torch-threads" in err
    assert len(err.strip().splitlines()) == 1
    assert files_digest(folder / "stopped") == before


def test_resume_takes_the_recorded_arguments_and_the_harmless_flags(stopped_ppo_run):
    import ppo_mujoco_modsel

    folder, _, _ = stopped_ppo_run
    run = str(folder / "stopped")
    args, agents = ppo_mujoco_modsel.parse_args(["--resume", run, "--seed", "1", "--torch-threads", "2",
                                                 "--checkpoint-every", "5", "--no-progress"])
    assert (args.env_id, args.total_timesteps, args.num_steps, args.seed) == ("Pusher-v5", 20000, 256, 1)
    assert [a.learning_rate for _, _, a in agents] == [1e-2, 1e-3, 1e-4]
    assert (args.torch_threads, args.checkpoint_every, args.progress, args.resume) == (2, 5.0, False, run)


def test_a_refused_flag_is_one_line_from_the_command_line(stopped_ppo_run):
    folder, _, _ = stopped_ppo_run
    result = resume(PPO, folder / "stopped", "--seed", "2")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert "--seed would change it" in result.stderr


def test_a_damaged_checkpoint_gives_one_line_and_keeps_every_file(stopped_ppo_run, tmp_path):
    folder, _, _ = stopped_ppo_run
    run = tmp_path / "damaged"
    shutil.copytree(folder / "stopped", run)
    path = run / checkpoints.CHECKPOINT_NAME
    path.write_bytes(path.read_bytes()[:-100])
    before = files_digest(run)
    result = resume(PPO, run)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert "is damaged" in result.stderr and "cut short" in result.stderr
    if (run / checkpoints.PREVIOUS_NAME).exists():  # the one before it is named, with the way to use it
        assert f"mv {run / checkpoints.PREVIOUS_NAME} {path}" in result.stderr
    assert files_digest(run) == before


def test_a_sigterm_stopped_run_resumes_exactly(stopped_ppo_run, tmp_path):
    folder, _, _ = stopped_ppo_run
    run = tmp_path / "stopped"
    shutil.copytree(folder / "stopped", run)
    result = resume(PPO, run, "--torch-threads", "1", "--checkpoint-every", "0")  # harmless flags are taken
    assert result.returncode == 0, result.stderr[-3000:]
    assert_same_run(run, folder / "reference")


def test_resume_errors_name_the_problem(tmp_path, stopped_ppo_run):
    folder, _, _ = stopped_ppo_run
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        (tmp_path / "missing", "no such run folder"),
        (empty, "no checkpoint in that folder"),
        (folder / "reference", "that run finished (summary.json is there)"),
    ]
    for run_dir, message in cases:
        result = resume(PPO, run_dir)
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
    dqn_on_ppo = resume(DQN, folder / "stopped")
    assert dqn_on_ppo.returncode == 2
    assert "that run was made by ppo_mujoco_modsel.py, not dqn_atari_modsel.py" in dqn_on_ppo.stderr
    again = subprocess.run([sys.executable, *PPO, "--runs-dir", str(folder), "--run-name", "reference", *QUIET],
                           capture_output=True, text=True, cwd=str(folder))
    assert again.returncode == 2 and "already exists; continue it with --resume" in again.stderr


CHEETAH = [os.path.join(ROOT, "ppo_mujoco_modsel.py"), "--env-id", "HalfCheetah-v4", "--no-shared-policy",
           "--total-timesteps", "16000", "--learning-rates", "1e-3", "1e-4", "--num-steps", "512", "--num-minibatches",
           "4", "--update-epochs", "2"]


def test_an_episode_past_the_grace_is_dropped_and_the_run_still_resumes_exactly(tmp_path):
    """SIGUSR1 with --preempt-grace 0: the episode in progress stops at its next check, no
    checkpoint is written for it, and resuming from the last one gives the uninterrupted run.

    The run freezes itself 384 steps into its sixth 1000-step episode (a check every 128 steps),
    and the signal reaches it there, well before that episode's last check at step 896."""
    reference = start(CHEETAH, tmp_path, "reference")
    name = "dropped"
    proc = start(CHEETAH, tmp_path, name, "--preempt-grace", "0", stop_at=5300)
    wait_until_frozen(proc)
    signal_frozen(proc, signal.SIGUSR1)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == checkpoints.RESUMABLE_EXIT, err[-2000:]
    assert "was dropped" in err, err[-2000:]
    after = checkpoints.read_meta(str(tmp_path / name / checkpoints.CHECKPOINT_NAME))
    assert (after["round"], after["global_step"]) == (5, 5000)  # the round before the signal
    assert "stopped by SIGUSR1" in err and f"the last checkpoint (round {after['round']}," in err
    result = resume(CHEETAH, tmp_path / name)
    assert result.returncode == 0, result.stderr[-3000:]
    finished(reference)
    assert_same_run(tmp_path / name, tmp_path / "reference")


# ---------------------------------------------------------------------------------------
# retired agents and checkpoints that cannot be written

PPO_RETIRING = PPO[:PPO.index("--learning-rates")] + ["--learning-rates", "50", "1e-3", "1e-4"] + \
    PPO[PPO.index("--num-steps"):]


def test_a_killed_run_with_a_retired_agent_resumes_exactly(tmp_path):
    """Agent 0 (lr = 50) diverges at its first update; a checkpoint after that keeps it retired."""
    reference = start(PPO_RETIRING, tmp_path, "reference")
    killed = start(PPO_RETIRING, tmp_path, "killed", stop_at=4000)
    wait_until_frozen(killed)
    state, _ = checkpoints.load_checkpoint(str(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME))
    assert state["selector"]["retired"].tolist() == [True, False, False]
    assert state["logger"]["retired"][0]["agent"] == 0
    kill_resume_and_compare(PPO_RETIRING, tmp_path, killed, reference)
    summary = json.loads((tmp_path / "killed" / "summary.json").read_text())
    assert [r["agent"] for r in summary["retired"]] == [0]


def test_a_checkpoint_that_cannot_be_written_leaves_the_last_one_whole(tmp_path):
    checkpoints.save_checkpoint(str(tmp_path), {"r": 1}, {"round": 1, "global_step": 10})
    before = (tmp_path / checkpoints.CHECKPOINT_NAME).read_bytes()
    # a folder where the temporary file goes: opening it fails as a full disk would, with OSError
    os.mkdir(tmp_path / (checkpoints.CHECKPOINT_NAME + ".tmp"))
    with pytest.raises(OSError):
        checkpoints.save_checkpoint(str(tmp_path), {"r": 2}, {"round": 2, "global_step": 20})
    assert (tmp_path / checkpoints.CHECKPOINT_NAME).read_bytes() == before
    assert checkpoints.load_checkpoint(str(tmp_path / checkpoints.CHECKPOINT_NAME))[0] == {"r": 1}


def test_a_failed_checkpoint_write_warns_and_the_run_goes_on(tmp_path, monkeypatch, capsys):
    import ppo_mujoco_modsel as ppo

    real_save, calls = checkpoints.save_checkpoint, []

    def full_disk_once(run_dir, state, meta):
        calls.append(meta["global_step"])
        if len(calls) == 1:
            raise OSError(28, "No space left on device")
        return real_save(run_dir, state, meta)

    monkeypatch.setattr(checkpoints, "save_checkpoint", full_disk_once)
    monkeypatch.chdir(tmp_path)
    summary = ppo.main([*PPO[1:], "--runs-dir", str(tmp_path), "--run-name", "run", "--no-progress", "--no-cuda",
                        *EVERY_ROUND, "--total-timesteps", "6000"])
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("warning: checkpoint")]
    assert len(warnings) == 1 and "No space left on device" in warnings[0] and "the run goes on" in warnings[0]
    assert summary["global_step"] == 6000 and len(calls) >= 2  # tried again, and written
    log = (tmp_path / "run" / "checkpoints.log").read_text()
    assert log.index("could not be written") < log.index("checkpoint: round")
