"""Every flag of both scripts, walked: under the default set-up (tiny budgets, real MuJoCo and
MinAtar; two of MinAtar's three networks, to keep it short), a flag given a value other than its default must either change what the run computes
(its rounds, updates and recommendation) or be refused in one line. A flag that is accepted and
changes nothing fails the test, unless it is listed below as one that only changes how a run is
executed, shown or stored, with the reason."""

from __future__ import annotations

import dataclasses
import json
import os
import typing

import pytest

import dqn_atari_modsel as dqn
import ppo_mujoco_modsel as ppo
from command_line import ConfigurationError

# Flags that change how a run executes, is shown or is stored, never the numbers it computes.
EXECUTION_ONLY = {
    "exp_name": "a part of the run folder's and the model file's names",
    "torch_deterministic": "cuDNN's determinism, on CUDA only",
    "cuda": "the device; without CUDA the run falls back to the CPU",
    "capture_video": "videos beside the run",
    "save_model": "model files beside the run",
    "runs_dir": "where the run folder goes",
    "run_name": "the run folder's name",
    "progress": "the progress line",
    "checkpoint_every": "how often a checkpoint is written (resume is exact at any interval)",
    "keep_checkpoint": "whether the last checkpoint stays",
    "preempt_grace": "how long a preempted episode may take",
    "numpy_update": "the numpy twin of the torch update (the same math, checked against it)",
    "torch_threads": "torch's intra-op threads",
    "learner_threads": "threads for the agents' gradient steps (the numbers of one thread, tested)",
}
# Flags a test of its own covers, as they need a service or a whole other run.
ELSEWHERE = {
    "track": "tests/test_tracking_eval.py (needs W&B, offline there)",
    "resume": "tests/test_checkpoints.py and tests/test_edges.py",
    "eval_episodes": "tests/test_tracking_eval.py",
}

PPO_BASE = ["--env-id", "Pusher-v5", "--total-timesteps", "1600", "--num-steps", "128", "--num-minibatches", "4",
            "--update-epochs", "2", "--seed", "3", "--no-progress", "--no-cuda"]
PPO_VALUES = {
    "seed": ["--seed", "4"], "selector": ["--selector", "round_robin"], "fixed_agent": ["--fixed-agent", "1"],
    "selector_c": ["--selector-c", "2"], "selector_delta": ["--selector-delta", "0.1"],
    "selector_d_min": ["--selector-d-min", "2"], "selector_horizon": ["--selector-horizon", "50"],
    "selector_window": ["--selector-window", "2"], "selector_warmup": ["--selector-warmup", "0.3"],
    "selector_commit": ["--selector-commit", "0.3"], "selector_eta": ["--selector-eta", "2"],
    "selector_schedule": ["--selector-schedule", "rounds"], "selector_early_stop": ["--selector-early-stop"],
    "selector_incumbent": ["--selector-incumbent", "3"], "return_range": ["--return-range", "-200", "0"],
    "return_normalization": ["--return-normalization", "quantile"],
    "learning_rates": ["--learning-rates", "1e-3", "1e-4"], "agents": ["--agents", "learning_rate=1e-3"],
    "env_id": ["--env-id", "Reacher-v4"], "total_timesteps": ["--total-timesteps", "1900"],
    "learning_rate": ["--learning-rate", "1e-3"], "anneal_lr": ["--anneal-lr"], "num_steps": ["--num-steps", "256"],
    "gamma": ["--gamma", "0.9"], "gae_lambda": ["--gae-lambda", "0.5"], "num_minibatches": ["--num-minibatches", "2"],
    "update_epochs": ["--update-epochs", "3"], "norm_adv": ["--no-norm-adv"], "clip_coef": ["--clip-coef", "0.05"],
    "clip_vloss": ["--no-clip-vloss"], "ent_coef": ["--ent-coef", "0.1"], "vf_coef": ["--vf-coef", "2"],
    "max_grad_norm": ["--max-grad-norm", "0.01"], "target_kl": ["--target-kl", "1e-6"],
    "desired_kl": ["--desired-kl", "0.001"], "hidden_size": ["--hidden-size", "32"],
    "activation": ["--activation", "relu"], "ortho_init": ["--no-ortho-init"], "log_std_init": ["--log-std-init", "-1"],
    "shared_policy": ["--no-shared-policy"], "share_rollouts": ["--share-rollouts"],
    "holdout_share": ["--holdout-share", "0.5"], "holdout_max_kl": ["--holdout-max-kl", "1e-4"],
    "holdout_window": ["--holdout-window", "3"], "holdout_refit": ["--holdout-refit"],
    "share_epochs": ["--share-epochs", "1"], "share_correction": ["--share-correction", "behaviour"],
    "share_dual_clip": ["--share-dual-clip", "5"], "share_from": ["--share-from", "better"], "wandb_project_name": ["--wandb-project-name", "other"],
    "wandb_entity": ["--wandb-entity", "someone"],
}
DQN_BASE = ["--env-id", "MinAtar/Breakout-v1", "--total-timesteps", "1200", "--learning-starts", "200",
            "--buffer-size", "1000", "--batch-size", "8", "--target-network-frequency", "100", "--torch-threads", "1",
            "--seed", "3", "--no-progress", "--no-cuda", "--architectures", "minatar", "minatar_tiny"]
DQN_VALUES = {
    **{key: value for key, value in PPO_VALUES.items() if key.startswith(("selector", "return", "wandb", "seed"))},
    "fixed_agent": ["--fixed-agent", "1"],
    "architectures": ["--architectures", "minatar_tiny", "minatar"], "agents": ["--agents", "architecture=minatar"],
    "env_id": ["--env-id", "MinAtar/Asterix-v1"], "total_timesteps": ["--total-timesteps", "1500"],
    "architecture": ["--architecture", "minatar_tiny"], "learning_rate": ["--learning-rate", "1e-2"],
    "buffer_size": ["--buffer-size", "300"], "gamma": ["--gamma", "0.5"], "tau": ["--tau", "0.5"],
    "target_network_frequency": ["--target-network-frequency", "50"], "batch_size": ["--batch-size", "16"],
    "start_e": ["--start-e", "0.5"], "end_e": ["--end-e", "0.5"], "exploration_fraction": ["--exploration-fraction", "0.5"],
    "learning_starts": ["--learning-starts", "100"], "train_frequency": ["--train-frequency", "2"],
    "share_replay": ["--no-share-replay"], "train_agents": ["--train-agents", "acting"],
    "shared_target": ["--shared-target"], "bf16": ["--bf16"],
}


def flags_of(args_class) -> list[str]:
    hints = typing.get_type_hints(args_class, include_extras=True)
    return [f.name for f in dataclasses.fields(args_class)
            if "Suppress" not in str(hints[f.name])]  # computed, not flags


# The selector's own flags show only over enough rounds for its rungs: each is tried, with the
# reference, on more and shorter rounds (independent agents, 100-step Pusher episodes).
PPO_MANY_ROUNDS = ["--no-shared-policy", "--learning-rates", "1e-2", "1e-3", "1e-4", "1e-5", "--total-timesteps", "8000",
                   "--selector-window", "5"]
DQN_MANY_ROUNDS = ["--total-timesteps", "3000", "--architectures", "minatar_tiny", "minatar_tiny", "minatar_tiny"]
SELECTOR_FLAGS = ("selector_window", "selector_early_stop", "selector_incumbent", "selector_eta", "selector_schedule")


def what_it_computes(main, argv: list[str], runs_dir) -> tuple | str:
    """The rounds, updates and recommendation of a run, or 'refused'."""
    try:
        summary = main([*argv, "--runs-dir", str(runs_dir)])
    except (ConfigurationError, SystemExit):
        return "refused"
    (run_dir,) = [p for p in runs_dir.iterdir() if p.is_dir()]
    rounds = (run_dir / "rounds.csv").read_text()
    return rounds, json.dumps(summary.get("agent_updates")), summary["recommended_agent"]


@pytest.mark.parametrize("script, main, base, values", [
    ("ppo", ppo.main, PPO_BASE, PPO_VALUES), ("dqn", dqn.main, DQN_BASE, DQN_VALUES)], ids=["ppo", "dqn"])
def test_every_flag_changes_the_run_or_is_refused(tmp_path, monkeypatch, script, main, base, values):
    monkeypatch.chdir(tmp_path)  # MuJoCo's log
    args_class = ppo.Args if script == "ppo" else dqn.Args
    flags = flags_of(args_class)
    untested = [f for f in flags if f not in values and f not in EXECUTION_ONLY and f not in ELSEWHERE]
    assert not untested, f"give these flags a value to try: {untested}"
    many = [*base, *(PPO_MANY_ROUNDS if script == "ppo" else DQN_MANY_ROUNDS)]
    references = {}
    for name, argv in (("base", base), ("many", many)):
        os.makedirs(tmp_path / name)
        references[name] = what_it_computes(main, argv, tmp_path / name)
        assert references[name] != "refused", name
    ignored = []
    for flag in flags:
        if flag not in values:
            continue
        runs_dir = tmp_path / flag
        os.makedirs(runs_dir)
        which = "many" if flag in SELECTOR_FLAGS else "base"
        if what_it_computes(main, [*(many if which == "many" else base), *values[flag]], runs_dir) == references[which]:
            ignored.append(flag)
    assert not ignored, f"{script}: accepted and changed nothing: {ignored}"
