"""Each script reads as its algorithm: from the loop in `main`, the gradient step is a few calls
down, through the methods a CleanRL reader looks for. Real runs at tiny budgets; the gradient
step is wrapped to record the call stack it runs under."""

from __future__ import annotations

import inspect

import pytest

pytest.importorskip("torch")

import dqn_atari_modsel as dqn  # noqa: E402
import ppo_mujoco_modsel as ppo  # noqa: E402
from ppo_fast import NumpyPPOLearner  # noqa: E402


def calls_from_main(monkeypatch, owner, method: str, run) -> list[str]:
    """The functions between the script's `main` and `owner.method` (both included) at its first call."""
    stacks = []
    original = getattr(owner, method)

    def recording(self, *args, **kwargs):
        if not stacks:
            names = [frame.function for frame in inspect.stack()[1:]]
            stacks.append(list(reversed(names[:names.index("main") + 1])) + [method])
        return original(self, *args, **kwargs)

    monkeypatch.setattr(owner, method, recording)
    run()
    assert stacks, f"{method} was never called"
    return stacks[0]


@pytest.mark.parametrize("flags", [[], ["--no-shared-policy"]], ids=["shared-policy", "independent"])
def test_ppo_gradient_step_is_four_calls_below_the_loop(monkeypatch, tmp_path, flags):
    monkeypatch.chdir(tmp_path)  # MuJoCo's log file
    argv = ["--env-id", "Pusher-v5", "--num-steps", "128", "--num-minibatches", "2", "--update-epochs", "1",
            "--total-timesteps", "400", "--runs-dir", str(tmp_path), "--no-progress", "--no-cuda", *flags]
    chain = calls_from_main(monkeypatch, NumpyPPOLearner, "train_minibatch", lambda: ppo.main(argv))
    assert chain == ["main", "play_round", "update", "_optimise", "train_minibatch"]


def test_dqn_gradient_step_is_three_calls_below_the_loop(monkeypatch, tmp_path):
    argv = ["--env-id", "MinAtar/Breakout-v1", "--no-share-replay", "--total-timesteps", "700",
            "--learning-starts", "300", "--buffer-size", "1000", "--runs-dir", str(tmp_path), "--no-progress",
            "--no-cuda"]
    chain = calls_from_main(monkeypatch, dqn.DQNBaseAgent, "gradient_step", lambda: dqn.main(argv))
    assert chain == ["main", "play_round", "learn_step", "gradient_step"]
