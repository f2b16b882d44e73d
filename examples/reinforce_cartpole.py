# REINFORCE with a learned baseline on CartPole-v1, selecting its step size online: the worked
# example of docs/your_agent.md, a base agent that is neither PPO nor DQN. Each candidate is a
# linear softmax policy with a linear state-value baseline, both updated at the end of each
# episode with the same step size, the hyperparameter selected over. --selector, --agents,
# --resume, --track, TensorBoard, rounds.csv and summary.json come from run_experiment.
#
# Usage:  python examples/reinforce_cartpole.py                            # 1, 0.1, 0.01, 0.001
#         python examples/reinforce_cartpole.py --learning-rates 0.3 0.03 --selector ucb
#         python examples/reinforce_cartpole.py --agents "learning_rate=0.1,gamma=0.95" "learning_rate=0.1"
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from typing import Optional

import gymnasium as gym
import numpy as np
import tyro

import checkpoints  # noqa: E402
from command_line import (SelectionArgs, apply_resume, base_agents, parse_command_line, check_selection_args,
                          exit_on_error, fail, one_line)
from selection_loop import AgentFailure, run_experiment

SCRIPT = os.path.basename(__file__)[: -len(".py")]
# 1 diverges (its baseline overflows within a few hundred episodes, and it is retired); 0.1 learns fastest
DEFAULT_LEARNING_RATES = [1.0, 0.1, 0.01, 0.001]
AGENT_KEYS = ("learning_rate", "gamma")  # what one --agents entry may set
SUITABLE_ENVS = "CartPole-v1, Acrobot-v1, MountainCar-v0"


@dataclass
class Args(SelectionArgs):
    exp_name: str = SCRIPT
    """the name of this experiment"""
    env_id: str = "CartPole-v1"
    """the id of the environment: a gymnasium env with a flat Box observation and Discrete actions"""
    total_timesteps: int = 100_000
    """total environment steps of all agents together"""
    learning_rates: Optional[list[float]] = None
    """the candidates' step sizes (None: 1, 0.1, 0.01, 0.001, unless --agents)"""
    agents: Optional[list[str]] = None
    """one "key=value,..." entry per candidate, over learning_rate and gamma"""
    learning_rate: float = 0.01
    """the step size of the policy and of its baseline, where neither --learning-rates nor --agents sets it"""
    gamma: float = 0.99
    """the discount factor of the returns the policy learns from"""


def check_env(env_id: str, capture_video: bool) -> Optional[int]:
    """Exit with one line unless `env_id` suits a linear softmax policy; its episode step limit."""
    try:
        env = gym.make(env_id, render_mode="rgb_array" if capture_video else None)
    except Exception as e:  # noqa: BLE001 - gymnasium raises several kinds for an unusable id
        fail(f"cannot make environment {env_id!r}: {one_line(e)}; e.g. {SUITABLE_ENVS}")
    if capture_video:
        try:  # a missing renderer would otherwise surface at the first recorded episode, mid-run
            env.reset(seed=0)
            env.render()
        except gym.error.DependencyNotInstalled as e:
            fail(f"--capture-video: {one_line(e)}")
    obs_space, act_space = env.observation_space, env.action_space
    env.close()
    if not (isinstance(obs_space, gym.spaces.Box) and len(obs_space.shape) == 1
            and isinstance(act_space, gym.spaces.Discrete)):
        fail(f"{env_id} has a {type(obs_space).__name__} observation and {type(act_space).__name__} actions; this "
             f"learner needs a flat Box observation and Discrete actions, e.g. {SUITABLE_ENVS}")
    return env.spec.max_episode_steps


def softmax(logits: np.ndarray) -> np.ndarray:
    z = np.exp(logits - logits.max(axis=-1, keepdims=True))  # a large logit must not overflow exp
    return z / z.sum(axis=-1, keepdims=True)


class ReinforceAgent:
    """One candidate: its own env, policy, baseline, generator and counters."""

    def __init__(self, index: int, args: Args, device, video_folder: Optional[str] = None):
        self.index, self.lr, self.gamma = index, args.learning_rate, args.gamma
        # All of this agent's randomness comes from (seed, index), so that it plays the same
        # episodes whichever other agents share the run, and whenever it is picked.
        env_seed, action_seed = np.random.SeedSequence(entropy=args.seed, spawn_key=(index,)).generate_state(2)
        self.env_seed = int(env_seed)
        env = gym.make(args.env_id, render_mode=None if video_folder is None else "rgb_array")
        self.env = env if video_folder is None else gym.wrappers.RecordVideo(env, video_folder)
        self.rng = np.random.default_rng(int(action_seed))
        features = self.env.observation_space.shape[0] + 1  # the observation and a constant
        self.theta = np.zeros((features, int(self.env.action_space.n)))
        self.w = np.zeros(features)
        self.steps = self.episodes = self.updates = 0

    def play_round(self, global_step: int, max_steps: int, writer, tick) -> tuple[bool, float, int, int]:
        """One episode from a reset, at most `max_steps` steps; (finished, return, length, steps taken)."""
        # Only the first reset takes the seed: later ones go on with the env's own generator,
        # which the checkpoint keeps.
        obs, _ = self.env.reset(seed=self.env_seed) if self.episodes == 0 else self.env.reset()
        self.episodes += 1
        trajectory = []
        for t in range(max_steps):
            x = np.append(obs, 1.0)
            probs = softmax(x @ self.theta)
            action = int(self.rng.choice(len(probs), p=probs))
            obs, reward, terminated, truncated, _ = self.env.step(action)
            self.steps += 1
            trajectory.append((x, action, float(reward)))
            if t % 256 == 255:
                tick(global_step + t + 1)  # progress line, SPS, and the preemption grace
            if terminated or truncated:
                x, actions, rewards = (np.array(column) for column in zip(*trajectory))
                self.learn(x, actions, rewards, global_step + t + 1, writer)
                return True, float(rewards.sum()), t + 1, t + 1
        # Cut short by the budget: the run ends here, and REINFORCE needs whole episodes.
        return False, float("nan"), max_steps, max_steps

    def learn(self, x: np.ndarray, actions: np.ndarray, rewards: np.ndarray, global_step: int, writer) -> None:
        returns = np.empty(len(rewards))
        future = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            future = rewards[t] + self.gamma * future
            returns[t] = future
        # Too large a step size makes the baseline's regression diverge until numbers overflow;
        # raising on the first overflow retires this agent before a NaN reaches its policy.
        try:
            with np.errstate(over="raise", invalid="raise"):
                advantages = returns - x @ self.w
                # the gradient of -log pi(a|s) with respect to the logits is pi - onehot(a)
                grad_logits = softmax(x @ self.theta)
                grad_logits[np.arange(len(actions)), actions] -= 1.0
                self.theta -= self.lr * x.T @ (advantages[:, None] * grad_logits) / len(x)
                self.w += self.lr * x.T @ advantages / len(x)
                baseline_mse = float(np.mean(advantages ** 2))
        except FloatingPointError as e:
            raise AgentFailure(f"floating-point error in update {self.updates + 1}: {one_line(e)}") from e
        self.updates += 1
        writer.add_scalar(f"agents/{self.index}/losses/baseline_mse", baseline_mse, global_step)

    def state_dict(self) -> dict:
        """What --save-model keeps of this agent."""
        return {"index": self.index, "learning_rate": self.lr, "gamma": self.gamma, "theta": self.theta,
                "w": self.w, "steps": self.steps, "updates": self.updates}

    def close(self) -> None:
        self.env.close()

    def checkpoint_state(self) -> dict:
        """Everything it needs to go on exactly, between two episodes."""
        return {"theta": self.theta, "w": self.w, "steps": self.steps, "episodes": self.episodes,
                "updates": self.updates, "rng": self.rng.bit_generator.state, "env": checkpoints.env_state(self.env)}

    def restore(self, state: dict) -> None:
        self.theta, self.w = np.array(state["theta"]), np.array(state["w"])
        self.steps, self.episodes, self.updates = int(state["steps"]), int(state["episodes"]), int(state["updates"])
        self.rng.bit_generator.state = state["rng"]
        checkpoints.restore_env_state(self.env, state["env"])


def train(argv: Optional[list[str]] = None) -> dict:
    """One run from these command-line arguments; returns its summary. Raises the typed errors
    of selection_loop (ConfigurationError, NoAgentLeft, RunStopped) for a caller to catch."""
    args = apply_resume(parse_command_line(Args, argv), argv, SCRIPT)
    agent_specs = base_agents(args, AGENT_KEYS, "learning_rates", "learning_rate", DEFAULT_LEARNING_RATES)
    check_selection_args(args, len(agent_specs))
    for i, (label, _, agent_args) in enumerate(agent_specs):
        if not (math.isfinite(agent_args.learning_rate) and agent_args.learning_rate > 0):
            fail(f"agent {i} ({label}): the step size must be positive and finite, got {agent_args.learning_rate}")
        if not 0 <= agent_args.gamma <= 1:
            fail(f"agent {i} ({label}): gamma must be in [0, 1], got {agent_args.gamma}")
    episode_steps = check_env(args.env_id, args.capture_video)

    def summary_extra(agents, device) -> dict:
        return {"learning_rates": [a.lr for a in agents], "agent_updates": [a.updates for a in agents]}

    return run_experiment(args, agent_specs, episode_steps, ReinforceAgent, summary_extra, SCRIPT)


def main(argv: Optional[list[str]] = None) -> dict:
    """The command line: `train`, with a typed error printed as one line and exited with its status."""
    with exit_on_error():
        return train(argv)


if __name__ == "__main__":
    main()
