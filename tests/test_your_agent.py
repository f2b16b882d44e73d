"""The worked example of docs/your_agent.md, examples/reinforce_cartpole.py: a base agent that is
neither PPO nor DQN goes through the same loop and gets what the two scripts get.

Every run is real CartPole-v1 at a budget of a few thousand steps; rounds.csv, TensorBoard and
summary.json are read back. The example's main() runs in this process, but for the run that
is killed, which has a process of its own.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import checkpoints  # noqa: E402
from command_line import NO_AGENT_LEFT_EXIT, ConfigurationError, base_agents  # noqa: E402
from selection_loop import BaseAgent, run_experiment
from test_checkpoints import QUIET, assert_same_run, start, wait_until_frozen  # noqa: E402

ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
torch = pytest.importorskip("torch")

EXAMPLE = os.path.join(ROOT, "examples", "reinforce_cartpole.py")
import reinforce_cartpole as example  # noqa: E402


def run_example(runs_dir, name: str, *flags: str) -> dict:
    example.main(["--runs-dir", str(runs_dir), "--run-name", name, "--no-progress", *flags])
    return json.loads((runs_dir / name / "summary.json").read_text())


def read_rounds(run_dir) -> list[dict]:
    with open(os.path.join(str(run_dir), "rounds.csv")) as f:
        return [{"step": int(r["global_step"]), "agent": int(r["agent"]), "return": float(r["episodic_return"]),
                 "length": int(r["episodic_length"])} for r in csv.DictReader(f)]


def read_scalars(run_dir) -> dict:
    acc = ea.EventAccumulator(str(run_dir), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_the_example_runs_end_to_end_and_logs_what_the_scripts_log(tmp_path):
    summary = run_example(tmp_path, "run", "--total-timesteps", "4000", "--learning-rates", "0.1", "0.01",
                          "--save-model")
    rounds = read_rounds(tmp_path / "run")
    assert summary["rounds"] == len(rounds) > 20
    assert summary["agent_labels"] == ["lr=0.1", "lr=0.01"] and summary["learning_rates"] == [0.1, 0.01]
    # the last episode, cut short by the budget, counts its steps but is neither reported nor learned from
    assert summary["global_step"] == sum(a["steps"] for a in summary["agents"]) == 4000
    assert rounds[-1]["step"] < 4000
    for agent in summary["agents"]:
        played = [r for r in rounds if r["agent"] == agent["index"]]
        assert agent["rounds"] == len(played) > 0
        assert summary["agent_updates"][agent["index"]] == len(played)  # one update per whole episode
    assert all(r["return"] == r["length"] for r in rounds)  # CartPole pays 1 a step
    assert summary["recommended_agent"] in (0, 1) and summary["certainty"]["verdict"]

    scalars = read_scalars(tmp_path / "run")
    assert scalars["charts/episodic_return"] == [(r["step"], r["return"]) for r in rounds]
    assert [v for _, v in scalars["selector/agent"]] == [r["agent"] for r in rounds]
    for i in (0, 1):
        updates = scalars[f"agents/{i}/losses/baseline_mse"]
        assert [s for s, _ in updates] == [r["step"] for r in rounds if r["agent"] == i]
        assert len(scalars[f"selector/fraction/{i}"]) == len(rounds)
    assert not os.path.exists(tmp_path / "run" / "checkpoint.ckpt")  # a finished run keeps none

    # --save-model: every agent's state_dict, and the recommended one's alone
    best = torch.load(tmp_path / "run" / "recommended_agent.cleanrl_model", weights_only=False)
    k = summary["recommended_agent"]
    assert best["script"] == "reinforce_cartpole" and best["label"] == summary["agent_labels"][k]
    assert best["index"] == k and best["steps"] == summary["agents"][k]["steps"] and best["theta"].shape == (5, 2)
    every = torch.load(tmp_path / "run" / "reinforce_cartpole.cleanrl_model", weights_only=False)
    assert [a["learning_rate"] for a in every["agents"]] == [0.1, 0.01]


def test_an_agent_plays_as_in_its_solo_run(tmp_path):
    """The seeding contract: agent 1's episodes do not depend on when it was picked or on agent 0."""
    run_example(tmp_path, "both", "--total-timesteps", "3000", "--learning-rates", "0.1", "0.01",
                "--selector", "round_robin")
    run_example(tmp_path, "solo", "--total-timesteps", "3000", "--learning-rates", "0.1", "0.01",
                "--selector", "fixed", "--fixed-agent", "1")
    shared = [r["return"] for r in read_rounds(tmp_path / "both") if r["agent"] == 1]
    solo = [r["return"] for r in read_rounds(tmp_path / "solo")]
    assert len(shared) > 10 and shared == solo[: len(shared)]
    assert shared != [r["return"] for r in read_rounds(tmp_path / "both") if r["agent"] == 0][: len(shared)]


def test_a_step_size_that_overflows_is_retired_and_the_run_goes_on(tmp_path, capsys):
    summary = run_example(tmp_path, "run", "--total-timesteps", "3000", "--learning-rates", "1000", "0.01",
                          "--selector", "round_robin")
    (retired,) = summary["retired"]
    assert retired["agent"] == 0 and retired["label"] == "lr=1000"
    assert retired["reason"].startswith("floating-point error in update") and "overflow" in retired["reason"]
    rounds = read_rounds(tmp_path / "run")
    assert any(r["agent"] == 0 for r in rounds)  # it learned for a while before it diverged
    assert all(r["agent"] == 1 for r in rounds if r["step"] > retired["step"])
    assert summary["global_step"] == 3000 and summary["recommended_agent"] == 1
    assert [a["retired"] for a in summary["agents"]] == [True, False]
    assert "agent 0 (lr=1000) failed at step" in capsys.readouterr().err
    assert read_scalars(tmp_path / "run")["selector/retired/0"] == [(retired["step"], 1.0)]


def test_when_every_agent_fails_the_run_says_so_and_keeps_its_summary(tmp_path):
    with pytest.raises(SystemExit) as stop:
        run_example(tmp_path, "run", "--total-timesteps", "3000", "--learning-rates", "1000")
    assert stop.value.code == NO_AGENT_LEFT_EXIT
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [r["agent"] for r in summary["retired"]] == [0] and summary["recommended_agent"] is None


class OnlyWhatTheGuideAsks:
    """The example's agent seen through the members docs/your_agent.md lists, with close() in
    place of an env attribute."""

    closed: list[int] = []

    def __init__(self, index, agent_args, device, video_folder):
        self.index, self._agent = index, example.ReinforceAgent(index, agent_args, device, video_folder)

    @property
    def steps(self) -> int:
        return self._agent.steps

    def play_round(self, global_step, max_steps, writer, tick):
        return self._agent.play_round(global_step, max_steps, writer, tick)

    def checkpoint_state(self) -> dict:
        return self._agent.checkpoint_state()

    def restore(self, state: dict) -> None:
        self._agent.restore(state)

    def state_dict(self) -> dict:
        return self._agent.state_dict()

    def close(self) -> None:
        self._agent.env.close()
        self.closed.append(self.index)


def test_the_loop_asks_for_no_more_than_the_guide(tmp_path):
    """No env attribute, no summary_extra, no --torch-threads, no saved-agent policy."""
    args = example.Args(total_timesteps=2000, learning_rates=[0.1, 0.01], runs_dir=str(tmp_path), run_name="bare",
                        progress=False, checkpoint_every=0.0)
    assert not hasattr(args, "torch_threads")
    specs = base_agents(args, example.AGENT_KEYS, "learning_rates", "learning_rate", [0.1])
    summary = run_experiment(args, specs, 500, OnlyWhatTheGuideAsks, None, "bare")
    assert summary["global_step"] == 2000 and summary["agent_labels"] == ["lr=0.1", "lr=0.01"]
    assert "learning_rates" not in summary and summary["env_id"] == "CartPole-v1"
    assert sorted(OnlyWhatTheGuideAsks.closed) == [0, 1]


@pytest.mark.parametrize("flags, message", [
    (["--env-id", "Pendulum-v1"], "needs a flat Box observation and Discrete actions, e.g. CartPole-v1"),
    (["--env-id", "NoSuchEnv-v0"], "cannot make environment 'NoSuchEnv-v0'"),
    (["--learning-rates", "0.1", "-1"], "agent 1 (lr=-1): the step size must be positive and finite"),
    (["--agents", "lr=0.1"], "valid keys: learning_rate, gamma"),
    (["--agents", "gamma=2"], "gamma must be in [0, 1]"),
    (["--eval-episodes", "3"], "--eval-episodes: reinforce_cartpole cannot play a saved agent"),
])
def test_bad_input_is_one_line_naming_what_is_valid(tmp_path, capsys, flags, message):
    with pytest.raises(SystemExit) as stop:
        run_example(tmp_path, "run", *flags)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    assert not os.path.exists(tmp_path / "run")  # refused before anything was written


def test_a_killed_run_resumes_exactly(tmp_path):
    """SIGKILL at a chosen step after a checkpoint, then --resume: the same run as one never
    stopped (rounds.csv, every TensorBoard scalar, summary.json). Only the killed run needs a
    process of its own; the uninterrupted one and the resumption run here."""
    flags = ["--total-timesteps", "20000", "--learning-rates", "0.1", "0.01"]
    killed = start([EXAMPLE, *flags], tmp_path, "killed", stop_at=3000)
    wait_until_frozen(killed)
    killed.kill()  # SIGKILL, from outside the process
    killed.communicate()
    meta = checkpoints.read_meta(str(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME))
    example.main(["--runs-dir", str(tmp_path), "--run-name", "reference", *flags, *QUIET])
    example.main(["--resume", str(tmp_path / "killed"), *QUIET])
    log = (tmp_path / "killed" / "checkpoints.log").read_text()
    assert f"resumed from checkpoint.ckpt: round {meta['round']}, step {meta['global_step']:,}" in log
    assert_same_run(tmp_path / "killed", tmp_path / "reference")


class KeepsAGenerator(OnlyWhatTheGuideAsks):
    def checkpoint_state(self) -> dict:
        return {**self._agent.checkpoint_state(), "episodes_left": (k for k in range(3))}


class RestoresUnderAnotherName(OnlyWhatTheGuideAsks):
    def restore(self, state: dict) -> None:
        self._agent.restore({**state, "steps": state["step_count"]})


class RestoresSomethingElse(OnlyWhatTheGuideAsks):
    def restore(self, state: dict) -> None:
        self._agent.restore({**state, "steps": int(state["steps"]) + 1})


class LacksClose:
    steps = 0

    def __init__(self, index, agent_args, device, video_folder):
        pass

    def play_round(self, global_step, max_steps, writer, tick):
        raise AssertionError("never played: refused at set-up")

    state_dict = checkpoint_state = restore = play_round


@pytest.mark.parametrize("agent_class, message", [
    (KeepsAGenerator, "agent 0 (lr=0.1): its checkpoint_state() cannot be saved (TypeError"),
    (RestoresUnderAnotherName, "agent 0 (lr=0.1): restore() fails on the state its checkpoint_state() gave (KeyError"),
    (RestoresSomethingElse, "agent 0 (lr=0.1): restore() does not take back the state its checkpoint_state() gave"),
    (LacksClose, "agent 0 (lr=0.1) is not a base agent: it lacks close"),
])
def test_an_agent_whose_state_does_not_round_trip_is_refused_before_training(tmp_path, agent_class, message):
    args = example.Args(total_timesteps=2000, learning_rates=[0.1, 0.01], runs_dir=str(tmp_path), run_name="run",
                        progress=False)
    specs = base_agents(args, example.AGENT_KEYS, "learning_rates", "learning_rate", [0.1])
    with pytest.raises(ConfigurationError) as refused:
        run_experiment(args, specs, 500, agent_class, None, "mine")
    assert str(refused.value).startswith(message)
    assert not os.path.exists(tmp_path / "run")  # nothing left behind
    assert isinstance(OnlyWhatTheGuideAsks(0, args, None, None), BaseAgent)


def test_the_guides_script_runs_as_written_and_refuses_a_bad_env_in_one_line(tmp_path):
    guide = open(os.path.join(ROOT, "docs", "your_agent.md")).read()
    section = guide[guide.index("## 1. The script"):guide.index("## 2. The base agent")]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    script = tmp_path / "my_script.py"
    script.write_text(code)
    env = {**os.environ, "PYTHONPATH": os.path.join(ROOT, "examples")}
    ran = subprocess.run([sys.executable, str(script), "--total-timesteps", "3000", "--no-progress", "--run-name",
                          "run"], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert ran.returncode == 0, ran.stderr[-2000:]
    summary = json.loads((tmp_path / "runs" / "run" / "summary.json").read_text())
    assert summary["global_step"] == 3000 and len(summary["agent_updates"]) == 4
    refused = subprocess.run([sys.executable, str(script), "--env-id", "CartPol-v1"], capture_output=True, text=True,
                             cwd=tmp_path, env=env, timeout=300)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert refused.stderr.startswith("error: cannot make environment 'CartPol-v1'")
