"""What a base agent saves and takes back, apart from the algorithm: `state_dict` (what
--save-model writes for it) and `checkpoint_state` / `restore` (everything it needs to go on
exactly as if it had not stopped, at a round boundary). The scripts' agent classes take these
as mixins, so that each class reads as its algorithm."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import torch

import checkpoints
from dqn_bf16 import refresh_copy
from env_setup import find_wrapper


class PPOAgentState:
    """For ppo_mujoco_modsel.PPOBaseAgent."""

    def state_dict(self) -> dict:
        obs_rms = self.env.get_wrapper_attr("obs_rms")
        return {
            "index": self.index,
            "learning_rate": self.lr,
            "model": self.learner.torch_state_dict(),  # loads into Agent(obs_dim, act_dim)
            "optimizer": self.learner.optimizer_state(),
            "obs_rms": {"mean": obs_rms.mean, "var": obs_rms.var, "count": obs_rms.count},
            "agent_args": dataclasses.asdict(self.args),  # its own flags: hidden_size, gamma, ...
            "steps": self.steps,
            "updates": self.updates,
        }

    # the rollout buffer's arrays, of which the first `pos` rows are filled
    _BUFFER = ("obs", "actions", "rewards", "terminated", "truncated", "final_obs")

    def checkpoint_state(self) -> dict:
        """Everything this agent needs to go on exactly as if it had not stopped, between two
        episodes: learner and Adam state, its filled rollout rows, counters, its generators
        and its env's (the wrappers' running statistics, the reward filter's discounted
        return, which runs on across time-limit truncations, and the env's own generators)."""
        env = self.env
        return {
            "learner": self.learner.checkpoint_state(),
            "buffer": {name: getattr(self, name)[: self.pos] for name in self.buffer_names},
            "pos": self.pos, "steps": self.steps, "updates": self.updates, "episodes": self.episodes,
            "learned_steps": self.learned_steps,
            "noise_rng": self.noise_rng.bit_generator.state, "shuffle_rng": self.shuffle_rng.bit_generator.state,
            "obs_rms": checkpoints.rms_state(env.get_wrapper_attr("obs_rms")),
            "return_rms": checkpoints.rms_state(env.get_wrapper_attr("return_rms")),
            "discounted_reward": np.array(env.get_wrapper_attr("discounted_reward")),
            "env": checkpoints.env_state(env),
            **({} if self.share is None else {"share_rng": self.share_rng.bit_generator.state,
                                              "shared_updates": self.shared_updates,
                                              "recent_returns": list(self.recent_returns)}),
        }

    def restore(self, state: dict) -> None:
        """Take up the state `checkpoint_state` gave, on a freshly built agent."""
        self.learner.restore(state["learner"])
        self.pos = int(state["pos"])
        for name in self.buffer_names:
            getattr(self, name)[: self.pos] = state["buffer"][name]
        if self.share is not None:
            self.share_rng.bit_generator.state = state["share_rng"]
            self.shared_updates = int(state["shared_updates"])
            # a checkpoint written before --share-from: the run shared every rollout, which needs none
            self.recent_returns = [float(r) for r in state.get("recent_returns", [])]
        self.steps, self.updates, self.episodes = int(state["steps"]), int(state["updates"]), int(state["episodes"])
        # a checkpoint written before this counter existed: every update was on a full buffer of its own
        self.learned_steps = int(state.get("learned_steps", self.updates * self.args.num_steps))
        self.noise_rng.bit_generator.state = state["noise_rng"]
        self.shuffle_rng.bit_generator.state = state["shuffle_rng"]
        env = self.env
        checkpoints.restore_rms(env.get_wrapper_attr("obs_rms"), state["obs_rms"])
        checkpoints.restore_rms(env.get_wrapper_attr("return_rms"), state["return_rms"])
        env.set_wrapper_attr("discounted_reward", np.array(state["discounted_reward"]))
        checkpoints.restore_env_state(env, state["env"])


class TorchPPOLearnerState:
    """For ppo_mujoco_modsel.TorchPPOLearner."""

    def torch_state_dict(self) -> dict:
        return self.net.state_dict()

    def optimizer_state(self) -> dict:
        return self.optimizer.state_dict()

    def checkpoint_state(self) -> dict:
        return {"model": self.net.state_dict(), "optimizer": self.optimizer.state_dict()}

    def restore(self, state: dict) -> None:
        self.net.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._sync()


class DQNAgentState:
    """For dqn_atari_modsel.DQNBaseAgent."""

    def state_dict(self) -> dict:
        return {
            "index": self.index,
            "architecture": self.arch,
            "agent_args": dataclasses.asdict(self.args),  # its own flags: learning_rate, epsilon schedule, ...
            "model": self.q_network.state_dict(),
            "target": self.target_network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "steps": self.steps,
            "updates": self.updates,
        }

    def checkpoint_state(self) -> dict:
        """Everything this agent needs to go on exactly as if it had not stopped, between two
        games: networks, Adam, replay memory, counters, its generators, and its env: the
        emulator (with ALE's generator), the wrappers' state that outlives a game and the
        env's own generators."""
        env = self.env
        return {
            "q_network": self.q_network.state_dict(), "target_network": self.target_network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            # a shared memory is saved once, by SharedReplay; this agent keeps only its own draws
            **({"replay": self.rb.state_dict()} if self.shared is None else
               {"replay_rng": self.replay_rng.bit_generator.state}),
            "steps": self.steps, "games": self.games, "updates": self.updates, "target_updates": self.target_updates,
            "learned_steps": self.learned_steps, "rng": self.rng.bit_generator.state,
            "game_stats": {k: getattr(self.stats_env, k) for k in ("score", "over", "final_score", "resets")},
            "env": checkpoints.env_state(env),
            **(self._atari_state() if self.stack > 1 else self._minatar_state()),
        }

    def _atari_state(self) -> dict:
        from atari_wrappers import EpisodicLife, MaxAndSkip  # here: a PPO user needs no Atari packages

        life, skip = find_wrapper(self.env, EpisodicLife), find_wrapper(self.env, MaxAndSkip)
        return {"ale": self.env.unwrapped.ale.cloneState(include_rng=True),
                "life": {"lives": life.lives, "was_real_done": life.was_real_done}, "skip_frames": skip._buf}

    def _minatar_state(self) -> dict:
        # the game (its grid, its sticky action and its generator) is a plain Python object
        game = self.env.unwrapped.game
        return {"minatar": {"random": game.random.get_state(), "last_action": game.last_action,
                            "game": {k: v for k, v in vars(game.env).items() if k != "random"}}}

    def load_networks(self, q_state: dict, target_state: dict, optimizer_state: dict) -> None:
        """The Q and target networks' weights and Adam's state (a checkpoint's, or a saved
        model's), with --bf16's copies cast from them."""
        self.q_network.load_state_dict(q_state)
        self.target_network.load_state_dict(target_state)
        if self.q_bf16 is not None:
            refresh_copy(self.q_bf16, self.q_network)
            refresh_copy(self.target_bf16, self.target_network)
        self.optimizer.load_state_dict(optimizer_state)
        # Adam's moments must have their parameter's memory layout (channels-last on CPU): the
        # fused kernel walks both tensors' memory in the same order.
        for param in self.q_network.parameters():
            moments = self.optimizer.state.get(param, {})
            for key, value in moments.items():
                if torch.is_tensor(value) and value.shape == param.shape:
                    moments[key] = torch.empty_like(param).copy_(value)

    def restore(self, state: dict) -> None:
        """Take up the state `checkpoint_state` gave, on a freshly built agent."""
        self.load_networks(state["q_network"], state["target_network"], state["optimizer"])
        if self.shared is None:
            self.rb.load_state_dict(state["replay"])  # its generator is self.replay_rng
        else:
            self.replay_rng.bit_generator.state = state["replay_rng"]
        self.steps, self.games = int(state["steps"]), int(state["games"])
        self.updates, self.target_updates = int(state["updates"]), int(state["target_updates"])
        self.learned_steps = int(state.get("learned_steps", 0))  # 0 for checkpoints written before the count
        self.rng.bit_generator.state = state["rng"]
        env = self.env
        for key, value in state["game_stats"].items():
            setattr(self.stats_env, key, value)
        if self.stack > 1:
            from atari_wrappers import EpisodicLife, MaxAndSkip

            env.unwrapped.ale.restoreState(state["ale"])
            life = find_wrapper(env, EpisodicLife)
            life.lives, life.was_real_done = state["life"]["lives"], state["life"]["was_real_done"]
            find_wrapper(env, MaxAndSkip)._buf[...] = state["skip_frames"]
        else:
            game, saved = env.unwrapped.game, state["minatar"]
            game.random.set_state(saved["random"])  # the game's own generator is this one object
            game.last_action = saved["last_action"]
            for key, value in saved["game"].items():
                setattr(game.env, key, copy.deepcopy(value))
        checkpoints.restore_env_state(env, state["env"])
