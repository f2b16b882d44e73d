# PPO with online model selection on MuJoCo (arXiv 2512.02214's step-size task), CleanRL style.
# Each round the selector picks a base agent, a whole CleanRL ppo_continuous_action learner, and
# it plays one episode and learns from it (the loop in `main`, the paper's Algorithm 2).
#
# Differences from CleanRL's ppo_continuous_action.py:
#  - M agents on one step budget, one env each (no vector env); an agent's update runs whenever
#    its own buffer holds num_steps transitions, also mid-episode. Defaults: --anneal-lr off,
#    three candidates (CleanRL's config, a KL-adaptive step size, lr 1e-4) whose policy's
#    log-std starts at -0.5;
#  - time-limit truncation bootstraps from V(final observation) (ppo_fast.next_state_values);
#  - on a CPU the update runs in ppo_fast.NumpyPPOLearner, the same step in numpy, and acting
#    uses the actor in numpy. To run an edited loss, pass --no-numpy-update (TorchPPOLearner
#    below), or edit both: tests/test_ppo_mujoco.py requires them to agree;
#  - --shared-policy: one policy for all, the selector picks whose update rule trains it;
#    --share-rollouts: agents also update on each other's rollouts (ppo_sharing.py).
#
#   python ppo_mujoco_modsel.py --env-id HalfCheetah-v4                     # the default candidates
#   python ppo_mujoco_modsel.py --learning-rates 1e-2 1e-3 1e-4 1e-5 1e-6 --selector d3rb   # the paper's
#   python ppo_mujoco_modsel.py --agents "ent_coef=0" "ent_coef=0.01"
from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass
from typing import Optional

# first, before numpy and mujoco: one BLAS thread, MuJoCo's set-up (ppo_fast.py)
from ppo_fast import (HIDDEN_ACTIVATIONS, LOG_2PI, LOG_RATIO_CAP, FastClipAction, FastNormalizeObservation,
                      FastNormalizeReward, NumpyPPOLearner, _clip10, gaussian_kl, kl_adaptive_lr, next_state_values)
import numpy as np
import gymnasium as gym
import torch
import torch.nn as nn
import torch.optim as optim
import tyro

import ppo_command_line
from command_line import SelectionArgs, exit_on_error, one_line, raising_errors
from env_setup import check_mujoco_env, make_with_video
from agent_state import PPOAgentState, TorchPPOLearnerState
from saved_agents import PPOPolicy
from selection_loop import AgentFailure, check_finite_arrays, env_call, start_run

# ppo_sharing.py and ppo_shared_policy.py import this file: run as a script, it is still one module
sys.modules.setdefault("ppo_mujoco_modsel", sys.modules[__name__])


@dataclass
class Args(SelectionArgs):
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    env_id: str = "HalfCheetah-v4"
    """the id of the environment"""
    total_timesteps: int = 1000000
    """total environment steps of all agents together"""

    # the base agents
    learning_rates: Optional[list[float]] = None
    """the base agents' learning rates (the paper's task: 1e-2 1e-3 1e-4 1e-5 1e-6); one rate is plain PPO"""
    agents: Optional[list[str]] = None
    """one "key=value,..." per base agent over the per-agent flags below, or a preset first (cleanrl, zoo:HalfCheetah ...); default: CleanRL's config, KL-adaptive and lr 1e-4, log_std_init=-0.5"""

    # each agent's algorithm: CleanRL ppo_continuous_action's defaults, except --anneal-lr, off
    # as in the authors' code for the paper (a selected agent's rate would otherwise decay on a
    # schedule set by the whole budget)
    learning_rate: float = 3e-4
    """each agent's learning rate, where neither --learning-rates nor --agents sets it"""
    anneal_lr: bool = False
    """anneal each agent's rate linearly over its own progress (its updates out of total_timesteps // num_steps)"""
    num_steps: int = 2048
    """the number of steps in each agent's rollout buffer"""
    gamma: float = 0.99
    """the discount factor gamma"""
    gae_lambda: float = 0.95
    """the lambda for the general advantage estimation"""
    num_minibatches: int = 32
    """the number of mini-batches"""
    update_epochs: int = 10
    """the K epochs to update the policy"""
    norm_adv: bool = True
    """toggles advantages normalization"""
    clip_coef: float = 0.2
    """the surrogate clipping coefficient"""
    clip_vloss: bool = True
    """toggles whether or not to use a clipped loss for the value function"""
    ent_coef: float = 0.0
    """coefficient of the entropy"""
    vf_coef: float = 0.5
    """coefficient of the value function"""
    max_grad_norm: float = 0.5
    """the maximum norm for the gradient clipping"""
    target_kl: Optional[float] = None
    """the target KL divergence threshold"""
    desired_kl: Optional[float] = None
    """KL-adaptive step size (rsl_rl's adaptive schedule): each minibatch, the rate moves by 1.5x toward a KL of desired_kl, within [1e-5, 1e-2], from --learning-rate (None: off)"""
    hidden_size: int = 64
    """the width of the actor's and the critic's two hidden layers"""
    activation: str = "tanh"
    """the hidden layers' activation: tanh (CleanRL's) or relu (rl-zoo3's tuned MuJoCo configs)"""
    ortho_init: bool = True
    """CleanRL's orthogonal initialisation; --no-ortho-init keeps PyTorch's default one (SB3's ortho_init=False)"""
    log_std_init: float = 0.0
    """the policy's initial log standard deviation, where --agents does not set it (the default candidates set -0.5)"""
    numpy_update: bool = True
    """on CPU, run the PPO update in numpy (same math as torch, faster for tiny networks); CUDA always uses torch"""
    torch_threads: int = 1
    """torch intra-op threads (1 is fastest for these tiny networks)"""
    shared_policy: bool = True
    """one policy for all candidates: each round the selector picks whose update rule (its flags, its Adam state) trains it next; --no-shared-policy: the paper's independent agents"""
    holdout_share: float = 0.25
    """--selector holdout: the share of each rollout (whole blocks of 1/32 of it) held out to compare the rules' updates; the update applied learns from the rest"""
    holdout_max_kl: float = 0.05
    """--selector holdout: a rule's update whose KL from the rollout's policy, on the held-out steps, is above this is not applied"""
    holdout_window: int = 1
    """--selector holdout: the rule applied has the best mean held-out estimate over the last this many updates (1: this update's alone)"""
    holdout_refit: bool = False
    """--selector holdout: the rule chosen then makes its update from the whole rollout, held-out steps included"""
    share_rollouts: bool = False
    """every full rollout also updates the other agents, off-policy, with V-trace-truncated advantages and value targets (about M times the update work)"""
    share_epochs: Optional[int] = None
    """with --share-rollouts, the epochs of each update on another agent's rollout (None: the agent's update_epochs)"""
    share_correction: str = "dual_clip"
    """with --share-rollouts, the loss on another agent's rollout: dual_clip (PPO's clip plus Ye et al.'s second clip), behaviour (PPO's clip alone) or decoupled (docs/agents.md)"""
    share_dual_clip: float = 3.0
    """with --share-correction dual_clip, the ratio above which a negative-advantage sample stops pushing (must exceed 1 + clip_coef)"""
    share_from: str = "all"
    """with --share-rollouts, whose rollouts an agent learns from: all, or better (only a collector whose last 10 episodes average at least this agent's)"""

    # computed from --num-steps and --num-minibatches, not a flag (CleanRL lists it as one)
    minibatch_size: tyro.conf.Suppress[int] = 0


# environment


def make_env(env_id: str, gamma: float, seed: int, video_folder: Optional[str] = None,
             video_every_episode: bool = False) -> gym.Env:
    """CleanRL's ppo_continuous_action wrapper stack for ONE (non-vector) environment. Innermost,
    RecordEpisodeStatistics's info["episode"]["r"] is the raw return, before reward scaling."""
    env = make_with_video(env_id, video_folder, video_every_episode)
    if not (isinstance(env.observation_space, gym.spaces.Box) and len(env.observation_space.shape) == 1):
        env = gym.wrappers.FlattenObservation(env)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env = FastClipAction(env)
    env = FastNormalizeObservation(env)
    env = gym.wrappers.TransformObservation(env, _clip10, env.observation_space)
    env = FastNormalizeReward(env, gamma=gamma)
    env = gym.wrappers.TransformReward(env, _clip10)
    env.action_space.seed(seed)
    return env


# network (CleanRL's Agent)


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 64, activation: str = "tanh",
                 ortho_init: bool = True, log_std_init: float = 0.0):
        super().__init__()
        act = ACTIVATIONS[activation]
        init = layer_init if ortho_init else (lambda layer, std=0.0: layer)  # PyTorch's own (SB3's ortho_init=False)
        self.critic = nn.Sequential(
            init(nn.Linear(obs_dim, hidden)),
            act(),
            init(nn.Linear(hidden, hidden)),
            act(),
            init(nn.Linear(hidden, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            init(nn.Linear(obs_dim, hidden)),
            act(),
            init(nn.Linear(hidden, hidden)),
            act(),
            init(nn.Linear(hidden, act_dim), std=0.01),
        )
        self.actor_logstd = nn.Parameter(torch.full((1, act_dim), float(log_std_init)))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def get_logprob_entropy_value(self, x: torch.Tensor, action: torch.Tensor):
        """log pi(a|x), entropy and V(x) of the diagonal Gaussian policy: torch.distributions.Normal's
        log_prob(a).sum(1) and entropy().sum(1), written out to skip the distribution object."""
        action_mean = self.actor_mean(x)
        logstd = self.actor_logstd.expand_as(action_mean)
        z = (action - action_mean) * torch.exp(-logstd)
        logprob = (-0.5 * z.pow(2) - logstd - 0.5 * LOG_2PI).sum(1)
        entropy = (0.5 + 0.5 * LOG_2PI + logstd).sum(1)
        return logprob, entropy, self.critic(x)


# --------------------------------------------------------------------------------------
# one PPO base agent: its rollout (play_round), GAE and its epochs of minibatches (update)


class PPOBaseAgent(PPOAgentState):
    """CleanRL's PPO learner for one env, driven one episode at a time."""

    def __init__(self, index: int, args: Args, device: torch.device, video_folder: Optional[str] = None):
        """`args` are this agent's own: the run's flags with its --agents overrides."""
        self.index, self.args = index, args
        self.lr = lr = args.learning_rate
        # All of this agent's randomness comes from (seed, index).
        net_seed, env_seed, noise_seed, shuffle_seed = np.random.SeedSequence(
            entropy=args.seed, spawn_key=(index,)
        ).generate_state(4)
        self.env_seed = int(env_seed)
        self.env = make_env(args.env_id, args.gamma, self.env_seed, video_folder)
        self.obs_dim = int(np.prod(self.env.observation_space.shape))
        self.act_dim = int(np.prod(self.env.action_space.shape))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(net_seed))  # one init, whichever learner runs it
            net = Agent(self.obs_dim, self.act_dim, args.hidden_size, args.activation, args.ortho_init,
                        args.log_std_init)
        self._hidden = HIDDEN_ACTIVATIONS[args.activation]
        if device.type == "cpu" and args.numpy_update:
            self.learner = NumpyPPOLearner(net, lr, args)
        else:
            self.learner = TorchPPOLearner(net, lr, args, device)
        self.noise_rng = np.random.default_rng(int(noise_seed))
        self.shuffle_rng = np.random.default_rng(int(shuffle_seed))
        n = args.num_steps  # the rollout buffer: numpy, preallocated
        self.obs = np.zeros((n, self.obs_dim), dtype=np.float32)
        self.actions = np.zeros((n, self.act_dim), dtype=np.float32)
        self.rewards = np.zeros(n, dtype=np.float32)
        self.terminated = np.zeros(n, dtype=bool)
        self.truncated = np.zeros(n, dtype=bool)
        self.final_obs = np.zeros((n, self.obs_dim), dtype=np.float32)  # valid where truncated
        self.pos = 0

        self.steps = 0  # this agent's environment steps
        self.updates = 0  # this agent's PPO updates
        self.episodes = 0
        self.num_updates_solo = max(1, args.total_timesteps // n)  # for --anneal-lr
        self.buffer_names = self._BUFFER
        self.share = None  # ppo_sharing.SharedRollouts, with --share-rollouts
        self.shared_updates = 0  # updates on other agents' rollouts
        self.learned_steps = 0  # the transitions that went into this agent's updates, its own and shared

    def play_round(self, global_step: int, max_steps: int, writer, tick) -> tuple[bool, float, int, int]:
        """Play one episode from a fresh reset (until `round_over`), at most `max_steps` steps, with a
        PPO update whenever the buffer is full; returns (finished, raw episodic return of its last
        episode, that episode's length, steps taken)."""
        obs = self.start_episode()
        n = self.args.num_steps
        for t in range(max_steps):
            action = self._act(obs)
            p = self.pos
            self.obs[p] = obs
            self.actions[p] = action
            obs, reward, terminated, truncated, info = env_call(self.env.step, action)
            self.rewards[p] = reward
            self.terminated[p] = terminated
            self.truncated[p] = truncated
            if truncated and not terminated:
                self.final_obs[p] = obs
            self.pos = p + 1
            self.steps += 1
            if self.pos == n:
                # may be mid-episode: bootstrap from the current observation
                self.update(obs, global_step + t + 1, writer)
            if (t & 127) == 127:
                tick(global_step + t + 1)
            if terminated or truncated:
                if self.round_over():
                    ep = info["episode"]
                    return True, float(ep["r"]), int(ep["l"]), t + 1
                obs = self.start_episode()
        return False, float("nan"), max_steps, max_steps

    def update(self, next_obs: np.ndarray, global_step: int, writer) -> None:
        args, learner = self.args, self.learner
        with self.updating():
            lr_now = self._set_rate()
            # A diverging agent is caught here, once per update: its rollout (actions, observations,
            # rewards), any overflow inside the numpy update, its losses and its parameters afterwards.
            check_finite_arrays("actions, observations or rewards in the rollout",
                                [self.actions, self.obs, self.rewards])
            try:
                with np.errstate(over="raise", invalid="raise", divide="raise"):
                    values, adv, ret = self.compute_gae(next_obs)
                    logprobs = learner.logprob(self.obs, self.actions)
                    stats, clipfracs = self._optimise(self.obs, self.actions, logprobs, adv, ret, values,
                                                      self.shuffle_rng, desired_kl=args.desired_kl)
            except ArithmeticError as e:
                raise AgentFailure(f"floating-point error in update {self.updates + 1}: {one_line(e)}") from e
            self._check_update(stats, f"update {self.updates + 1}")
        self.updates += 1
        self.learned_steps += len(self.obs)
        self.pos = 0
        self._log_update(stats, clipfracs, values, ret, lr_now, global_step, writer)
        if self.share is not None:
            rollout = (self.raw_obs, self.actions, self.raw_rewards, self.terminated, self.truncated,
                       self.raw_final_obs, np.array(self._obs_norm.raw, dtype=np.float64))
            self.share.after_update(self, rollout, logprobs, global_step, writer)

    def compute_gae(self, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advantages and returns of the full buffer; returns (values, advantages, returns)."""
        args, n = self.args, self.args.num_steps
        learner = self.learner
        trunc_idx = np.flatnonzero(self.truncated & ~self.terminated)
        v = learner.value(self.obs).astype(np.float64)
        boot_obs = np.concatenate([self.final_obs[trunc_idx], np.asarray(next_obs, dtype=np.float32)[None]])
        boot_v = learner.value(boot_obs).astype(np.float64)
        # GAE restarts at every episode boundary inside the buffer.
        next_v = next_state_values(v, boot_v, self.terminated, self.truncated)
        done = self.terminated | self.truncated
        deltas = self.rewards.astype(np.float64) + args.gamma * next_v - v
        cont = (args.gamma * args.gae_lambda) * (~done)
        adv = np.empty(n, dtype=np.float64)
        last = 0.0
        for t in range(n - 1, -1, -1):
            last = deltas[t] + cont[t] * last
            adv[t] = last
        return v, adv, adv + v

    def _optimise(self, obs, actions, logprobs, adv, ret, values, rng, norm_adv: bool | None = None,
                  epochs: int | None = None, dual_clip: float | None = None,
                  desired_kl: float | None = None) -> tuple[dict, list]:
        """CleanRL's epochs of shuffled minibatches on one batch (stopping early past target_kl);
        returns the last minibatch's statistics and every minibatch's clip fraction. Only an
        agent's updates on its own rollouts adapt its rate (`desired_kl`): another agent's data
        is far from this policy by construction."""
        args, learner, n = self.args, self.learner, len(obs)
        learner.begin_update(obs, actions, logprobs.astype(np.float32), adv.astype(np.float32),
                             ret.astype(np.float32), values.astype(np.float32), norm_adv, dual_clip, desired_kl)
        clipfracs, stats = [], {}
        for epoch in range(args.update_epochs if epochs is None else epochs):
            perm = rng.permutation(n)
            # minibatches of minibatch_size (another agent's rollout may be of another length:
            # its remainder joins the last minibatch)
            minibatches = np.array_split(perm, max(1, n // args.minibatch_size))
            for k, idx in enumerate(minibatches):
                # the KL estimates are only read from each epoch's last minibatch
                stats = learner.train_minibatch(idx, want_kl=k == len(minibatches) - 1)
                clipfracs.append(stats["clipfrac"])
            if args.target_kl is not None and float(stats["approx_kl"]) > args.target_kl:
                break
        if hasattr(learner, "end_update"):
            learner.end_update()
        return stats, clipfracs

    def _act(self, obs: np.ndarray) -> np.ndarray:
        """Sample a ~ N(mu(obs), std) with the numpy actor (no torch call per step)."""
        w, b, logstd = self.learner.actor_arrays()
        h = self._hidden(obs @ w[0] + b[0])
        h = self._hidden(h @ w[1] + b[1])
        mean = h @ w[2] + b[2]
        return mean + np.exp(logstd) * self.noise_rng.standard_normal(self.act_dim, dtype=np.float32)

    def start_episode(self) -> np.ndarray:
        """Reset the env (seeded on its first episode); its first observation."""
        obs, _ = env_call(self.env.reset, seed=self.env_seed) if self.episodes == 0 else env_call(self.env.reset)
        self.episodes += 1
        return obs

    def round_over(self) -> bool:
        """Whether the episode just ended closes the round: always for an agent of its own (a
        shared policy's candidate plays on until an episode that follows its own update)."""
        return True

    @property
    def policy_updates(self) -> int:
        """The updates its policy has had, over which --anneal-lr runs: its own."""
        return self.updates

    def updating(self):
        """What an update runs inside: nothing for an agent of its own (a shared policy's candidate
        lends the policy its rule here, and puts the policy back if the update fails)."""
        return contextlib.nullcontext()

    def _set_rate(self) -> float:
        """The step size this update starts from: --anneal-lr runs over the policy's progress
        (`policy_updates`), as in its solo run."""
        if not self.args.anneal_lr:
            return self.lr
        frac = max(0.0, 1.0 - self.policy_updates / self.num_updates_solo)
        self.learner.set_lr(frac * self.lr)
        return frac * self.lr

    def _log_update(self, stats: dict, clipfracs: list, values, ret, lr_now: float, global_step: int, writer) -> None:
        """CleanRL's per-update TensorBoard charts, under this agent's tags."""
        var_y = np.var(ret)
        explained_var = np.nan if var_y == 0 else 1 - np.var(ret - values) / var_y
        i = self.index
        if self.args.desired_kl is not None:  # the rate the KL rule left after this update's minibatches
            lr_now = self.learner.lr
        writer.add_scalar(f"agents/{i}/charts/learning_rate", lr_now, global_step)
        writer.add_scalar(f"agents/{i}/updates", self.updates, global_step)
        writer.add_scalar(f"agents/{i}/losses/value_loss", float(stats["v_loss"]), global_step)
        writer.add_scalar(f"agents/{i}/losses/policy_loss", float(stats["pg_loss"]), global_step)
        writer.add_scalar(f"agents/{i}/losses/entropy", float(stats["entropy"]), global_step)
        writer.add_scalar(f"agents/{i}/losses/old_approx_kl", float(stats["old_approx_kl"]), global_step)
        writer.add_scalar(f"agents/{i}/losses/approx_kl", float(stats["approx_kl"]), global_step)
        writer.add_scalar(f"agents/{i}/losses/clipfrac", float(np.mean([float(c) for c in clipfracs])), global_step)
        writer.add_scalar(f"agents/{i}/losses/explained_variance", float(explained_var), global_step)

    def _check_update(self, stats: dict, what: str) -> None:
        losses = {key: float(stats[key]) for key in ("v_loss", "pg_loss", "entropy")}
        if not all(math.isfinite(v) for v in losses.values()):
            raise AgentFailure(f"non-finite loss in {what}: " + ", ".join(f"{k} {v}" for k, v in losses.items()))
        check_finite_arrays(f"parameters after {what}", self.learner.parameters())

    def close(self) -> None:
        self.env.close()


# --------------------------------------------------------------------------------------
# the loop: the paper's Algorithm 2


def main(argv: Optional[list[str]] = None) -> dict:
    """One run: the paper's Algorithm 2 over PPO base agents; returns its summary. A typed error
    (command_line's ConfigurationError, NoAgentLeft, RunStopped) is printed as one line and
    exited with its status."""
    with exit_on_error():
        args, agent_specs = parse_args(argv)
        _, max_episode_steps = check_mujoco_env(args.env_id)  # one clear line on a bad env, before any agent
        make_agent, link_agents = agent_classes(args)
        with start_run(args, agent_specs, max_episode_steps, make_agent, SCRIPT, link_agents,
                       saved_policy=PPOPolicy) as run:
            for i in run.rounds():  # the selector picks base agent i
                try:  # i plays one episode from a reset, with a PPO update whenever its rollout buffer is full
                    run.end_round(i, run.agents[i].play_round(run.global_step, run.steps_left, run.writer, run.tick))
                except AgentFailure as failure:  # diverged or crashed: retired, and the run goes on
                    run.end_round(i, failure)
        return run.finish(summary_extra(args, run.agents))


# --------------------------------------------------------------------------------------
# the loss and the optimiser step of one minibatch (the agent's `_optimise` calls them), with torch autograd


def ppo_loss(net: Agent, batch: tuple, mb_inds: torch.Tensor, args: Args, norm_adv: bool,
             dual_clip: float | None = None) -> tuple[torch.Tensor, dict]:
    """CleanRL's PPO loss on one minibatch (`mb_inds` into `batch`: observations, actions, old
    log-probabilities, advantages, returns, old values): the clipped surrogate, the value loss
    (clipped with --clip-vloss) and the entropy bonus; returns the loss and its statistics. On a
    CPU the run uses its numpy twin, ppo_fast.NumpyPPOLearner.train_minibatch (the same math,
    faster for small networks; tests/test_ppo_mujoco.py holds them to each other). `dual_clip`
    c bounds a negative-advantage sample's loss at -c A (Ye et al. 2020, --share-rollouts)."""
    b_obs, b_actions, b_logprobs, b_advantages, b_returns, b_values = batch
    newlogprob, entropy, newvalue = net.get_logprob_entropy_value(b_obs[mb_inds], b_actions[mb_inds])
    logratio = newlogprob - b_logprobs[mb_inds]
    ratio = logratio.clamp(max=LOG_RATIO_CAP).exp()  # why the cap: ppo_fast.LOG_RATIO_CAP
    with torch.no_grad():
        old_approx_kl = (-logratio).mean()
        approx_kl = ((ratio - 1) - logratio).mean()
        clipfrac = ((ratio - 1.0).abs() > args.clip_coef).float().mean()
    mb_advantages = b_advantages[mb_inds]
    if norm_adv:
        mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)
    pg_loss1 = -mb_advantages * ratio
    pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
    pg_per_sample = torch.max(pg_loss1, pg_loss2)
    if dual_clip is not None:
        bound = -dual_clip * mb_advantages
        pg_per_sample = torch.where((mb_advantages < 0) & (pg_per_sample > bound), bound, pg_per_sample)
    pg_loss = pg_per_sample.mean()
    newvalue = newvalue.view(-1)
    if args.clip_vloss:
        v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
        v_clipped = b_values[mb_inds] + torch.clamp(newvalue - b_values[mb_inds], -args.clip_coef, args.clip_coef)
        v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
        v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
    else:
        v_loss = 0.5 * ((newvalue - b_returns[mb_inds]) ** 2).mean()
    entropy_loss = entropy.mean()
    loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef
    return loss, {"pg_loss": pg_loss.detach(), "v_loss": v_loss.detach(), "entropy": entropy_loss.detach(),
                  "old_approx_kl": old_approx_kl, "approx_kl": approx_kl, "clipfrac": clipfrac}


class TorchPPOLearner(TorchPPOLearnerState):
    """CleanRL's update with torch autograd (used on CUDA, and as the numpy one's reference)."""

    def __init__(self, net: Agent, lr: float, args: Args, device: torch.device):
        self.args, self.net, self.device = args, net.to(device), device
        self.optimizer = optim.Adam(self.net.parameters(), lr=lr, eps=1e-5)
        self.params = list(self.net.parameters())
        self._sync()

    def begin_update(self, obs, actions, logprobs, advantages, returns, values, norm_adv: bool | None = None,
                     dual_clip: float | None = None, desired_kl: float | None = None):
        t = lambda arr: torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32)).to(self.device)  # noqa: E731
        self.batch = tuple(t(a) for a in (obs, actions, logprobs, advantages, returns, values))
        self.norm_adv = self.args.norm_adv if norm_adv is None else norm_adv
        self.dual_clip = dual_clip
        self.desired_kl = desired_kl
        if desired_kl is not None:
            with torch.no_grad():
                self.old_mu = self.net.actor_mean(self.batch[0]).cpu().numpy()
            self.old_logstd = self.net.actor_logstd.detach().cpu().numpy().reshape(-1).copy()

    def train_minibatch(self, idx: np.ndarray, want_kl: bool = True) -> dict:
        """One minibatch step; `want_kl` is the numpy twin's (torch computes the KL figures anyway)."""
        args = self.args
        b_obs = self.batch[0]
        mb_inds = torch.from_numpy(idx).to(self.device)
        loss, stats = ppo_loss(self.net, self.batch, mb_inds, args, self.norm_adv, self.dual_clip)
        if self.desired_kl is not None:
            with torch.no_grad():
                mu = self.net.actor_mean(b_obs[mb_inds]).cpu().numpy()
            logstd = self.net.actor_logstd.detach().cpu().numpy().reshape(-1)
            kl = gaussian_kl(self.old_mu[idx], self.old_logstd, mu, logstd)
            self.set_lr(kl_adaptive_lr(self.lr, kl, self.desired_kl))
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.params, args.max_grad_norm)
        self.optimizer.step()
        return stats

    def end_update(self) -> None:
        self._sync()

    def _sync(self) -> None:
        lin = [m for m in self.net.actor_mean if isinstance(m, nn.Linear)]
        self._w = [m.weight.detach().cpu().numpy().T.copy() for m in lin]
        self._b = [m.bias.detach().cpu().numpy().copy() for m in lin]
        self._logstd = self.net.actor_logstd.detach().cpu().numpy().reshape(-1).copy()

    def actor_arrays(self):
        return self._w, self._b, self._logstd

    def set_lr(self, lr: float) -> None:
        self.optimizer.param_groups[0]["lr"] = lr

    @property
    def lr(self) -> float:
        return float(self.optimizer.param_groups[0]["lr"])

    def parameters(self) -> list:
        return self.params

    @torch.no_grad()
    def value(self, x: np.ndarray) -> np.ndarray:
        return self.net.get_value(torch.from_numpy(x).to(self.device)).view(-1).cpu().numpy()

    @torch.no_grad()
    def logprob(self, x: np.ndarray, a: np.ndarray) -> np.ndarray:
        t = lambda arr: torch.from_numpy(arr).to(self.device)  # noqa: E731
        return self.net.get_logprob_entropy_value(t(x), t(a))[0].cpu().numpy()



# --------------------------------------------------------------------------------------
# what `main` builds the run from


SCRIPT = os.path.basename(__file__)[: -len(".py")]


def parse_args(argv: Optional[list[str]] = None) -> tuple[Args, list]:
    """The run's flags and its base agents, [(label, overrides, agent args)], all checked
    (ppo_command_line.py; the default candidates are its DEFAULT_AGENTS)."""
    return ppo_command_line.parse_args(Args, argv, SCRIPT)


def agent_classes(args: Args):
    """What `start_run` builds the base agents with: (make_agent, link_agents). By default the
    candidates are update rules of one shared policy (ppo_shared_policy.py); with
    --no-shared-policy, independent PPO learners, linked by --share-rollouts (ppo_sharing.py)."""
    if args.shared_policy:
        from ppo_shared_policy import HeldOutCandidate, SharedPolicy, SharedPolicyCandidate

        return HeldOutCandidate if args.selector == "holdout" else SharedPolicyCandidate, SharedPolicy
    from ppo_sharing import SharedRollouts

    return PPOBaseAgent, SharedRollouts if args.share_rollouts else None


def summary_extra(args: Args, agents: list) -> dict:
    """This script's own summary.json entries."""
    extra = {"learning_rates": [a.lr for a in agents], "agent_updates": [a.updates for a in agents]}
    if args.selector == "holdout":
        extra["rule_choice"] = agents[0].comparison.summary()
    if args.share_rollouts:
        extra["agent_shared_updates"] = [a.shared_updates for a in agents]
    return extra


def train(argv: Optional[list[str]] = None) -> dict:
    """`main` for your own code: a typed error is raised for you to catch, not printed and exited."""
    with raising_errors():
        return main(argv)


if __name__ == "__main__":
    main()
