"""A saved base agent (what --save-model writes for it), played outside training as CleanRL's
evaluations play one: `PPOPolicy` for ppo_mujoco_modsel.py, `DQNPolicy` for dqn_atari_modsel.py.
Used by a run's --eval-episodes and by evaluation.load_agent. Each imports its own script only
when it is built, so a PPO user needs none of the Atari packages, nor the reverse."""

from __future__ import annotations

import numpy as np
import torch

from env_setup import find_wrapper


class PPOPolicy:
    """A saved PPO agent (what --save-model writes for it), as CleanRL's evaluation plays one:
    the actor's mean action (`stochastic`: a sample from its Gaussian, as in training), on
    observations normalised with the statistics saved with the agent, frozen. Used by
    --eval-episodes and evaluation.load_agent."""

    def __init__(self, payload: dict, source: str):
        import ppo_mujoco_modsel as ppo  # here: a DQN user need not have MuJoCo, nor the reverse

        self._script = ppo
        self.args, self.source = payload["args"], source
        self.label, self.index = payload.get("label", "agent"), payload.get("index")
        self.env_id = self.args["env_id"]
        self.obs_rms = payload["obs_rms"]
        self.own = {**self.args, **payload.get("agent_args", {})}  # the run's flags with this agent's own
        model = payload["model"]
        obs_dim = model["actor_mean.0.weight"].shape[1]
        act_dim = model["actor_mean.4.weight"].shape[0]
        # a model saved before the activation was a flag is CleanRL's tanh network
        self.net = ppo.Agent(obs_dim, act_dim, self.own["hidden_size"], self.own.get("activation", "tanh"))
        self.net.load_state_dict(model)
        self.net.eval()
        self.rng = np.random.default_rng(0)
        self.stochastic = False

    def make_env(self, seed: int, video_folder: str | None = None):
        """The training wrapper stack, with the saved observation statistics frozen in it."""
        ppo = self._script
        env = ppo.make_env(self.env_id, self.own["gamma"], seed, video_folder, video_every_episode=True)
        layer = find_wrapper(env, ppo.FastNormalizeObservation)
        rms = layer.obs_rms
        # a tensor in a model file, a numpy array in a run's own --eval-episodes
        rms.mean = torch.as_tensor(self.obs_rms["mean"], dtype=torch.float64).numpy().copy()
        rms.var = torch.as_tensor(self.obs_rms["var"], dtype=torch.float64).numpy().copy()
        rms.count = float(self.obs_rms["count"])
        layer.update_running_mean = False
        return env

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for one normalised observation (as the env from `make_env` gives it)."""
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
            mean = self.net.actor_mean(x)[0].numpy()
        if not self.stochastic:
            return mean
        std = np.exp(self.net.actor_logstd.detach().numpy().reshape(-1))
        return mean + std * self.rng.standard_normal(mean.shape).astype(np.float32)

    def play(self, episodes: int, seed: int, stochastic: bool = False, video_folder: str | None = None) -> list[float]:
        """Raw episodic returns of `episodes` episodes on a fresh env seeded with `seed`."""
        self.stochastic, self.rng = stochastic, np.random.default_rng(seed)
        env = self.make_env(seed, video_folder)
        returns = []
        try:
            for k in range(episodes):
                obs, _ = env.reset(seed=seed) if k == 0 else env.reset()
                while True:
                    obs, _, terminated, truncated, info = env.step(self.act(obs))
                    if terminated or truncated:
                        returns.append(float(info["episode"]["r"]))
                        break
        finally:
            env.close()
        return returns

    def describe(self) -> str:
        return "sampled actions" if self.stochastic else "the mean action"


EVAL_EPSILON = 0.05  # CleanRL's dqn evaluation


class DQNPolicy:
    """A saved DQN agent (what --save-model writes for it), as CleanRL's evaluation plays one:
    ε-greedy with ε = 0.05 (`stochastic`: the ε it had at its last training step) on the same
    DeepMind preprocessing as training, one whole game (all lives) per episode. Used by
    --eval-episodes and evaluation.load_agent."""

    def __init__(self, payload: dict, source: str):
        import dqn_atari_modsel as dqn  # here: a PPO user need not have the Atari packages

        self._script = dqn
        self.args, self.source = payload["args"], source
        self.label, self.index = payload.get("label", "agent"), payload.get("index")
        self.env_id = self.args["env_id"]
        model = payload["model"]
        last_layer = max((k for k in model if k.endswith(".weight")), key=lambda k: int(k.split(".")[1]))
        num_actions, in_channels = model[last_layer].shape[0], model["network.0.weight"].shape[1]
        self.q_network = dqn.QNetwork(payload["architecture"], num_actions, in_channels)
        self.q_network.load_state_dict(model)
        self.q_network.eval()
        self.num_actions = num_actions
        own = {**self.args, **payload.get("agent_args", {})}  # the run's flags with this agent's own
        self.training_epsilon = dqn.linear_schedule(own["start_e"], own["end_e"],
                                                    own["exploration_fraction"] * own["total_timesteps"],
                                                    int(payload.get("steps", 0)))
        self.epsilon = EVAL_EPSILON
        self.rng = np.random.default_rng(0)

    def make_env(self, seed: int, video_folder: str | None = None):
        return self._script.make_env(self.env_id, seed, video_folder, video_every_episode=True)

    def act(self, obs: np.ndarray) -> int:
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.num_actions))
        with torch.inference_mode():
            return int(self.q_network(torch.from_numpy(np.asarray(obs)).unsqueeze(0)).argmax(1).item())

    def play(self, episodes: int, seed: int, stochastic: bool = False, video_folder: str | None = None) -> list[float]:
        """Unclipped scores of `episodes` whole games (all lives) on a fresh env seeded with `seed`."""
        self.epsilon = self.training_epsilon if stochastic else EVAL_EPSILON
        self.rng = np.random.default_rng(seed)
        env = self.make_env(seed, video_folder)
        stats = find_wrapper(env, self._script.GameStats)
        scores = []
        try:
            for k in range(episodes):
                obs, _ = env.reset(seed=seed) if k == 0 else env.reset()
                resets = stats.resets
                while True:
                    obs, _, terminated, truncated, _ = env.step(self.act(obs))
                    if terminated or truncated:
                        if stats.over:
                            break
                        obs, _ = env.reset()  # a lost life: the game goes on
                        if stats.resets != resets or stats.over:
                            break
                scores.append(float(stats.final_score))
        finally:
            env.close()
        return scores

    def describe(self) -> str:
        return f"epsilon-greedy, epsilon {self.epsilon:g}"
