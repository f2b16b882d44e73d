"""--share-rollouts for ppo_mujoco_modsel.py: every full rollout of one agent also updates the
other agents, off-policy, with V-trace-truncated advantages and value targets (the paper's
appendix, "Sharing data via importance sampling"). Not needed to read the algorithm: the
script's PPOBaseAgent calls `SharedRollouts.after_update` after its own update when sharing is on."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from command_line import one_line
from env_setup import find_wrapper
from ppo_fast import FastNormalizeObservation, FastNormalizeReward, _clip10, next_state_values
from ppo_mujoco_modsel import PPOBaseAgent
from selection_loop import AgentFailure, SharedLearning


# --------------------------------------------------------------------------------------
# --share-rollouts: every full rollout also updates the other agents, off-policy


class SharedRollouts(SharedLearning):
    """--share-rollouts: after an agent's own update on its full rollout, every other live
    agent updates on that rollout too (PPOBaseAgent.learn_from), as the paper's appendix
    "Sharing data via importance sampling" (arXiv 2512.02214) proposes. Each agent still
    collects and updates on its own rollouts exactly as without sharing; the extra updates
    cost about M times the update work. An agent whose shared update fails is retired after
    the round; the agent that plays goes on."""

    def __init__(self, agents: list[PPOBaseAgent], is_live):
        super().__init__()
        self.agents, self.is_live = agents, is_live
        for agent in agents:
            enable_sharing(agent, self)

    def after_update(self, source: PPOBaseAgent, rollout: tuple, behaviour_logprobs, global_step: int, writer) -> None:
        behaviour = np.asarray(behaviour_logprobs, dtype=np.float64)
        # --share-from all: every live agent learns; better: those whose level is at most the collector's
        floor = recent_level(source) if source.args.share_from == "better" else np.inf
        for agent in self.agents:
            if agent is source or self.has_failed(agent.index) or not self.is_live(agent.index):
                continue
            if recent_level(agent) > floor:
                continue
            try:
                learn_from(agent, rollout, behaviour, global_step, writer)
            except AgentFailure as e:  # retired after this round; the agent that plays goes on
                self.record_failure(agent.index, f"on agent {source.index}'s rollout: {e.reason}")


# --share-from better compares the mean raw return of each agent's last this many episodes
RECENT_EPISODES = 10


def recent_level(agent: PPOBaseAgent) -> float:
    """The mean raw return of the agent's last RECENT_EPISODES finished episodes; -inf before its
    first, so that an agent yet to finish an episode learns from every rollout (--share-from
    better: a collector whose level is below an agent's does not update it, so that the agent
    ahead is not pulled back towards worse behaviour, while the ones behind learn from it)."""
    return float(np.mean(agent.recent_returns)) if agent.recent_returns else -np.inf


def enable_sharing(agent: PPOBaseAgent, share: SharedRollouts) -> None:
    """Also keep the raw (unnormalised) observations and rewards, which other agents
    re-normalise with their own statistics (RawRollout), and a generator for the shared updates'
    shuffles (the own updates keep theirs, as in the solo run)."""
    n, env = agent.args.num_steps, agent.env
    agent.share = share
    agent.raw_obs = np.zeros((n, agent.obs_dim), dtype=np.float64)
    agent.raw_rewards = np.zeros(n, dtype=np.float64)
    agent.raw_final_obs = np.zeros((n, agent.obs_dim), dtype=np.float64)
    agent.buffer_names = agent._BUFFER + ("raw_obs", "raw_rewards", "raw_final_obs")
    agent._obs_norm, agent._reward_norm = find_wrapper(env, FastNormalizeObservation), find_wrapper(env, FastNormalizeReward)
    agent.env = RawRollout(env, agent)
    seed = np.random.SeedSequence(entropy=agent.args.seed, spawn_key=(agent.index, 1)).generate_state(1)[0]
    agent.share_rng = np.random.default_rng(int(seed))
    agent.recent_returns = []  # raw returns of its last RECENT_EPISODES finished episodes


class RawRollout(gym.Wrapper):
    """Outermost on a sharing agent's env: each step's raw observation, raw reward and, at a
    time-limit truncation, raw final observation, written beside the agent's rollout buffer at
    the row its step fills (agent.pos); each finished episode's raw return in agent.recent_returns."""

    def __init__(self, env: gym.Env, agent: PPOBaseAgent):
        super().__init__(env)
        self.agent = agent

    def step(self, action):
        agent, p = self.agent, self.agent.pos
        agent.raw_obs[p] = agent._obs_norm.raw  # the observation the action was taken on
        obs, reward, terminated, truncated, info = self.env.step(action)
        agent.raw_rewards[p] = agent._reward_norm.raw_reward
        if truncated and not terminated:
            agent.raw_final_obs[p] = agent._obs_norm.raw
        if (terminated or truncated) and "episode" in info:
            agent.recent_returns = [*agent.recent_returns, float(info["episode"]["r"])][-RECENT_EPISODES:]
        return obs, reward, terminated, truncated, info


def learn_from(agent: PPOBaseAgent, rollout: tuple, behaviour_logprobs: np.ndarray, global_step: int, writer) -> None:
    """Agent `agent`'s PPO update on another agent's full rollout (--share-rollouts; the paper's appendix
    "Sharing data via importance sampling", arXiv 2512.02214).

    - The raw observations and rewards are normalised with THIS agent's statistics, frozen:
      they describe the states its own policy visits and its network was trained on.
    - `--share-correction behaviour`: the surrogate's ratio is pi_self / pi_behaviour (the
      collecting agent's policy, before its own update), clipped as PPO clips. `dual_clip`:
      the same, with Ye et al. 2020's second clip ("Mastering complex control in MOBA games
      with deep reinforcement learning"): a sample with A < 0 has loss min(PPO's, -c A), so
      one whose ratio is past c stops pushing instead of pushing with weight ratio.
      `decoupled` (Hilton et al. 2021, "Batch size-invariance for policy optimization"):
      the ratio is pi_self / pi_proximal, pi_proximal being this agent's policy before this
      update, clipped as PPO clips, so the trust region sits around this agent's policy;
      each sample's loss is weighted by rho_t = min(1, pi_proximal / pi_behaviour), V-trace's
      truncated policy-gradient weight. The advantages are normalised over the rollout
      before the weighting (a per-minibatch normalisation would give the samples weighted
      near 0 an advantage again).
    - Advantages and value targets: V-trace (Espeholt et al. 2018) with rho_bar = c_bar = 1
      and GAE's lambda in the traces, rho_t = c_t = min(1, ratio_t):
          D_t = rho_t delta_t + gamma lambda c_t D_{t+1}   (0 past an episode's end)
          value target_t = V(s_t) + D_t,   advantage_t = delta_t + gamma lambda D_{t+1}.
      The advantage leaves out rho_t, because the surrogate's ratio (behaviour) or the
      sample weight (decoupled) already weights step t. Where the data is this agent's own
      (ratio 1) both are exactly its GAE.
    - Episode ends and time-limit truncations are handled as in compute_gae.
    """
    raw_obs, actions, raw_rewards, terminated, truncated, raw_final_obs, raw_next_obs = rollout
    args, learner = agent.args, agent.learner
    obs_rms, obs_eps = agent._obs_norm.obs_rms, agent._obs_norm.epsilon
    scale = np.sqrt(agent._reward_norm.return_rms.var + agent._reward_norm.epsilon)
    what = f"shared update {agent.shared_updates + 1}"
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            def normalise(x):
                return _clip10(np.float32((x - obs_rms.mean) / np.sqrt(obs_rms.var + obs_eps)))

            obs = normalise(raw_obs)
            rewards = _clip10(raw_rewards / scale).astype(np.float64)
            trunc_idx = np.flatnonzero(truncated & ~terminated)
            v = learner.value(obs).astype(np.float64)
            boot_v = learner.value(np.concatenate([normalise(raw_final_obs[trunc_idx]),
                                                   normalise(raw_next_obs)[None]])).astype(np.float64)
            proximal = learner.logprob(obs, actions)  # this agent's policy before the update
            # min(1, ratio), from a log-ratio capped at 0: another policy's log-ratio can pass exp's range
            truncated_ratio = np.exp(np.minimum(proximal.astype(np.float64) - behaviour_logprobs, 0.0))
            adv, targets = vtrace_advantages(rewards, v, boot_v, terminated, truncated, truncated_ratio,
                                             args.gamma, args.gae_lambda)
            if args.share_correction == "decoupled":
                if args.norm_adv:
                    adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
                stats, clipfracs = agent._optimise(obs, actions, proximal, truncated_ratio * adv, targets, v,
                                                  agent.share_rng, norm_adv=False, epochs=args.share_epochs)
            else:
                dual_clip = args.share_dual_clip if args.share_correction == "dual_clip" else None
                stats, clipfracs = agent._optimise(obs, actions, behaviour_logprobs, adv, targets, v,
                                                  agent.share_rng, epochs=args.share_epochs, dual_clip=dual_clip)
    except ArithmeticError as e:
        raise AgentFailure(f"floating-point error in {what}: {one_line(e)}") from e
    agent._check_update(stats, what)
    agent.shared_updates += 1
    agent.learned_steps += len(raw_obs)
    i = agent.index
    writer.add_scalar(f"agents/{i}/shared/updates", agent.shared_updates, global_step)
    writer.add_scalar(f"agents/{i}/shared/mean_truncated_ratio", float(truncated_ratio.mean()), global_step)
    writer.add_scalar(f"agents/{i}/shared/clipfrac", float(np.mean([float(c) for c in clipfracs])), global_step)


def vtrace_advantages(rewards, values, boot_values, terminated, truncated, c, gamma: float, lam: float):
    """Advantages and value targets of a rollout collected by another policy (PPOBaseAgent.learn_from):
    V-trace's corrections with truncated weights c_t = rho_t = min(1, pi/pi_behaviour) and lambda
    in the traces. `boot_values` are V at the truncated steps' final observations, then V after
    the rollout's last step, as in compute_gae. With c = 1 this is compute_gae's GAE exactly."""
    n = len(rewards)
    deltas = rewards + gamma * next_state_values(values, boot_values, terminated, truncated) - values
    cont = (gamma * lam) * ~(terminated | truncated)
    correction = np.empty(n, dtype=np.float64)  # D_t = v_t - V(s_t)
    adv = np.empty(n, dtype=np.float64)
    later = 0.0  # D_{t+1}
    for t in range(n - 1, -1, -1):
        adv[t] = deltas[t] + cont[t] * later
        later = c[t] * deltas[t] + cont[t] * c[t] * later
        correction[t] = later
    return adv, values + correction
