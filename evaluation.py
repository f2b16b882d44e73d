"""Load a saved base agent and play it outside training: scripts/evaluate.py, `--eval-episodes`
and your own code use these two functions.

    from evaluation import load_agent
    agent = load_agent("runs/HalfCheetah-v4__ppo_mujoco_modsel__d3rb_budget__1__1797000000")
    returns = agent.play(10, seed=0)        # or: env = agent.make_env(seed=0); agent.act(obs)

`load_agent(RUN_DIR)` reads the recommended agent (`recommended_agent.cleanrl_model`, written by
`--save-model`); `load_agent(RUN_DIR, agent=i)` reads agent i from the file with every agent.

How they play, as CleanRL's evaluations do:
- PPO: the actor's mean action, on observations normalised with the statistics saved with the
  agent, frozen (they do not move during evaluation); `stochastic=True` samples the action
  from the policy's Gaussian, as in training.
- DQN: ε-greedy with ε = 0.05 on the same DeepMind preprocessing as training, one whole game
  (all lives) per episode; `stochastic=True` uses the ε the agent had at its last training step.
"""

from __future__ import annotations

import glob
import json
import os

import numpy as np

RECOMMENDED_FILE = "recommended_agent.cleanrl_model"
EVAL_EPSILON = 0.05  # CleanRL's dqn evaluation


class ModelFileError(Exception):
    """A model file that is missing or cannot be read; the message names it."""


def _read(path: str) -> dict:
    import torch

    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: no such model file (it is written by --save-model)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - whatever torch.load raises, the file is not one of ours
        raise ModelFileError(f"{path} is damaged or not a saved model ({type(e).__name__})") from None
    if not isinstance(payload, dict) or "args" not in payload:
        raise ModelFileError(f"{path} is not a model file of these scripts (no recorded arguments)")
    return payload


def model_path(run_dir: str, agent: int | None = None) -> str:
    """The file `load_agent` reads for `agent` (None: the recommended one) in `run_dir`."""
    if agent is None:
        return os.path.join(run_dir, RECOMMENDED_FILE)
    every = [p for p in glob.glob(os.path.join(run_dir, "*.cleanrl_model")) if not p.endswith(RECOMMENDED_FILE)]
    if not every:
        raise ModelFileError(f"{os.path.join(run_dir, '<exp_name>.cleanrl_model')}: no file with every agent in "
                             f"{run_dir} (it is written by --save-model)")
    return every[0]


def load_agent(path: str, agent: int | None = None):
    """The saved agent in `path` (a run folder or a .cleanrl_model file): a `PPOPolicy` or a
    `DQNPolicy`. Raises ModelFileError naming the file if it is missing or cannot be read."""
    if os.path.isdir(path):
        path = model_path(path, agent)
    payload = _read(path)
    if "agents" in payload:  # the file with every agent
        agents = payload["agents"]
        index = 0 if agent is None else agent
        if not 0 <= index < len(agents):
            raise ModelFileError(f"{path} holds agents 0..{len(agents) - 1}, not agent {index}")
        labels = payload.get("labels") or [f"agent {i}" for i in range(len(agents))]
        payload = {"args": payload["args"], "label": labels[index], "script": payload.get("script"),
                   **agents[index]}
    return policy_from_payload(payload, source=path)


def policy_from_payload(payload: dict, source: str = "memory"):
    """A policy from one agent's saved state (what `--save-model` writes for it)."""
    script = payload.get("script") or ("dqn_atari_modsel" if "architecture" in payload else "ppo_mujoco_modsel")
    cls = DQNPolicy if script.startswith("dqn") else PPOPolicy
    try:
        return cls(payload, source)
    except (KeyError, RuntimeError, ValueError) as e:
        raise ModelFileError(f"{source} does not hold a loadable {script} agent ({type(e).__name__}: {e})") from None


class PPOPolicy:
    """A saved PPO agent: the actor's mean (or a sample), observation statistics frozen."""

    def __init__(self, payload: dict, source: str):
        import torch

        import ppo_mujoco_modsel as ppo

        self.ppo, self.args, self.source = ppo, payload["args"], source
        self.label, self.index = payload.get("label", "agent"), payload.get("index")
        self.env_id = self.args["env_id"]
        self.obs_rms = payload["obs_rms"]
        self.own = {**self.args, **payload.get("agent_args", {})}  # the run's flags with this agent's own
        hidden = self.own["hidden_size"]
        model = payload["model"]
        obs_dim = model["actor_mean.0.weight"].shape[1]
        act_dim = model["actor_mean.4.weight"].shape[0]
        self.net = ppo.Agent(obs_dim, act_dim, hidden)
        self.net.load_state_dict(model)
        self.net.eval()
        self.torch = torch
        self.rng = np.random.default_rng(0)
        self.stochastic = False

    def make_env(self, seed: int, video_folder: str | None = None):
        """The training wrapper stack, with the saved observation statistics frozen in it."""
        env = self.ppo.make_env(self.env_id, self.own["gamma"], seed, video_folder, video_every_episode=True)
        layer = env
        while not isinstance(layer, self.ppo.FastNormalizeObservation):
            layer = layer.env
        rms = layer.obs_rms
        rms.mean = np.array(self.obs_rms["mean"], dtype=np.float64)
        rms.var = np.array(self.obs_rms["var"], dtype=np.float64)
        rms.count = float(self.obs_rms["count"])
        layer.update_running_mean = False
        return env

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for one normalised observation (as the env from `make_env` gives it)."""
        with self.torch.no_grad():
            x = self.torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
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


class DQNPolicy:
    """A saved DQN agent: ε-greedy with ε = 0.05 (or its training ε with `stochastic`)."""

    def __init__(self, payload: dict, source: str):
        import torch

        import dqn_atari_modsel as dqn

        self.dqn, self.args, self.source = dqn, payload["args"], source
        self.label, self.index = payload.get("label", "agent"), payload.get("index")
        self.env_id = self.args["env_id"]
        model = payload["model"]
        last_layer = max((k for k in model if k.endswith(".weight")), key=lambda k: int(k.split(".")[1]))
        num_actions = model[last_layer].shape[0]
        self.q_network = dqn.QNetwork(payload["architecture"], num_actions)
        self.q_network.load_state_dict(model)
        self.q_network.eval()
        self.num_actions = num_actions
        own = {**self.args, **payload.get("agent_args", {})}  # the run's flags with this agent's own
        self.training_epsilon = dqn.linear_schedule(own["start_e"], own["end_e"],
                                                    own["exploration_fraction"] * own["total_timesteps"],
                                                    int(payload.get("steps", 0)))
        self.torch = torch
        self.epsilon = EVAL_EPSILON
        self.rng = np.random.default_rng(0)

    def make_env(self, seed: int, video_folder: str | None = None):
        return self.dqn.make_env(self.env_id, seed, video_folder, video_every_episode=True)

    def act(self, obs: np.ndarray) -> int:
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.num_actions))
        with self.torch.inference_mode():
            return int(self.q_network(self.torch.from_numpy(np.asarray(obs)).unsqueeze(0)).argmax(1).item())

    def play(self, episodes: int, seed: int, stochastic: bool = False, video_folder: str | None = None) -> list[float]:
        """Unclipped scores of `episodes` whole games (all lives) on a fresh env seeded with `seed`."""
        self.epsilon = self.training_epsilon if stochastic else EVAL_EPSILON
        self.rng = np.random.default_rng(seed)
        env = self.make_env(seed, video_folder)
        stats = self.dqn._find_wrapper(env, self.dqn.GameStats)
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


def eval_seed(run_seed: int) -> int:
    """A seed of its own for evaluation, from the run's seed: no agent's env uses it (agents
    draw theirs from (seed, index) with small indices)."""
    return int(np.random.SeedSequence(entropy=run_seed, spawn_key=(10_000,)).generate_state(1)[0])


def evaluate(policy, run_dir: str, episodes: int, seed: int, stochastic: bool = False,
             video: bool = False, writer=None) -> dict:
    """Play `episodes` episodes, write eval.json into `run_dir` and eval/episodic_return into its
    TensorBoard (`writer`, or a new one on `run_dir`); returns what eval.json holds."""
    video_folder = os.path.join(run_dir, "videos", "eval") if video else None
    returns = policy.play(episodes, seed, stochastic=stochastic, video_folder=video_folder)
    own_writer = writer is None
    if own_writer:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(run_dir)
    for k, r in enumerate(returns):
        writer.add_scalar("eval/episodic_return", r, k)
    if own_writer:
        writer.close()
    result = {"agent": policy.index, "label": policy.label, "env_id": policy.env_id, "episodes": len(returns),
              "seed": seed, "policy": policy.describe(), "stochastic": stochastic, "returns": returns,
              "mean": float(np.mean(returns)), "std": float(np.std(returns)), "model": policy.source,
              "videos": video_folder}
    tmp = os.path.join(run_dir, "eval.json.tmp")
    with open(tmp, "w") as f:
        json.dump(result, f, indent=2)
    os.replace(tmp, os.path.join(run_dir, "eval.json"))
    return result
