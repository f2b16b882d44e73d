"""Agents that learn from each other's data: --share-replay / --train-agents (DQN) and
--share-rollouts (PPO).

The off-policy targets are checked against GAE and against V-trace's definition written as a
sum; the runs are real ALE and MuJoCo with tiny budgets, read back from summary.json,
rounds.csv and TensorBoard. With sharing off, runs stay bit-identical to the recorded ones
(tests/test_same_runs_as_before.py); the exact resumption of a shared-memory DQN run after
SIGKILL is in tests/test_checkpoints.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def run(script: str, args: list[str], runs_dir, timeout: int = 600) -> subprocess.CompletedProcess:
    cmd = [sys.executable, os.path.join(ROOT, script), "--runs-dir", str(runs_dir), "--no-cuda", "--no-progress",
           *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=str(runs_dir))


def read_run(runs_dir, name: str):
    run_dir = os.path.join(str(runs_dir), name)
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        rounds = f.read()
    acc = ea.EventAccumulator(run_dir, size_guidance={ea.SCALARS: 0})
    acc.Reload()
    scalars = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
    return summary, rounds, scalars


# ---------------------------------------------------------------------------------------
# the off-policy advantages and value targets


def vtrace_by_definition(rewards, values, next_values, done, c, gamma, lam):
    """v_s = V(s) + sum_t gamma^(t-s) (prod_{i<t} lam c_i) rho_t delta_t within the episode, with
    rho = c; the advantage is delta_s + gamma lam (v_{s+1} - V(s+1)). Written as the sum."""
    n = len(rewards)
    delta = rewards + gamma * next_values - values
    targets, adv = np.empty(n), np.empty(n)
    for s in range(n):
        total, trace = 0.0, 1.0
        for t in range(s, n):
            total += (gamma ** (t - s)) * trace * c[t] * delta[t]
            if done[t]:
                break
            trace *= lam * c[t]
        targets[s] = values[s] + total
    for s in range(n):
        later = 0.0 if done[s] or s == n - 1 else targets[s + 1] - values[s + 1]
        adv[s] = delta[s] + gamma * lam * later
    return adv, targets


def test_vtrace_matches_its_definition_with_truncated_weights():
    import ppo_sharing

    rng = np.random.default_rng(0)
    n = 40
    rewards, values = rng.normal(size=n), rng.normal(size=n)
    terminated = np.zeros(n, bool)
    truncated = np.zeros(n, bool)
    terminated[11], truncated[25] = True, True
    boot = rng.normal(size=2)  # V at step 25's final observation, then V after the last step
    ratio = np.exp(rng.normal(scale=0.5, size=n))
    c = np.minimum(1.0, ratio)
    assert (c < 1).any() and (ratio > 1).any()
    adv, targets = ppo_sharing.vtrace_advantages(rewards, values, boot, terminated, truncated, c, 0.99, 0.95)
    next_values = np.append(values[1:], boot[1])
    next_values[25], next_values[11] = boot[0], 0.0
    want_adv, want_targets = vtrace_by_definition(rewards, values, next_values, terminated | truncated, c, 0.99, 0.95)
    np.testing.assert_allclose(adv, want_adv, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(targets, want_targets, rtol=1e-12, atol=1e-12)


def test_on_policy_vtrace_is_the_agents_own_gae(tmp_path):
    """On a real Hopper rollout, with every weight 1, the shared-update targets are compute_gae's."""
    os.chdir(tmp_path)  # MuJoCo's log file
    import ppo_mujoco_modsel as ppo
    import ppo_sharing
    import torch
    from torch.utils.tensorboard import SummaryWriter

    args, specs = ppo.parse_args(["--env-id", "Hopper-v4", "--learning-rates", "3e-4", "--num-steps", "300",
                                  "--num-minibatches", "4"])
    agent = ppo.PPOBaseAgent(0, specs[0][2], torch.device("cpu"))
    writer = SummaryWriter(str(tmp_path / "tb"))
    steps = 0
    while agent.pos < args.num_steps - 1 and steps < 250:  # several episodes, no update yet
        finished, _, _, taken = agent.play_round(steps, args.num_steps - 1 - agent.pos, writer, lambda s: None)
        steps += taken
    assert agent.terminated[: agent.pos].any(), "the rollout should hold an episode end"
    next_obs = np.zeros(agent.obs_dim, np.float32)
    n = agent.pos
    for name in ("obs", "actions", "rewards", "terminated", "truncated", "final_obs"):
        getattr(agent, name)[n:] = getattr(agent, name)[n - 1]
    values, gae, returns = agent.compute_gae(next_obs)
    trunc_idx = np.flatnonzero(agent.truncated & ~agent.terminated)
    boot = agent.learner.value(np.concatenate([agent.final_obs[trunc_idx], next_obs[None]])).astype(np.float64)
    adv, targets = ppo_sharing.vtrace_advantages(agent.rewards.astype(np.float64), values, boot, agent.terminated,
                                         agent.truncated, np.ones(args.num_steps), args.gamma, args.gae_lambda)
    np.testing.assert_array_equal(adv, gae)
    np.testing.assert_array_equal(targets, returns)
    writer.close()


# ---------------------------------------------------------------------------------------
# PPO --share-rollouts


# round robin drops no agent, so every rollout updates all three to the end
PPO_SHARED = ["--env-id", "Hopper-v4", "--learning-rates", "3e-4", "1e-3", "1e-4", "--num-steps", "256",
              "--num-minibatches", "4", "--update-epochs", "2", "--total-timesteps", "2000", "--no-shared-policy",
              "--share-rollouts",
              "--selector", "round_robin"]


@pytest.mark.parametrize("flags", [["--share-correction", "behaviour"],
                                   ["--share-correction", "dual_clip", "--share-dual-clip", "1.5"],
                                   ["--share-correction", "decoupled", "--share-epochs", "1"]])
def test_a_shared_rollout_run_gives_the_same_result_twice(tmp_path, flags):
    runs = [run("ppo_mujoco_modsel.py", [*PPO_SHARED, *flags, "--run-name", name], tmp_path) for name in ("a", "b")]
    assert all(p.returncode == 0 for p in runs), runs[0].stderr[-3000:]
    (sa, ra, ta), (sb, rb, tb) = read_run(tmp_path, "a"), read_run(tmp_path, "b")
    assert ra == rb
    assert {k: v for k, v in ta.items() if k != "charts/SPS"} == {k: v for k, v in tb.items() if k != "charts/SPS"}
    for key in ("agent_updates", "agent_shared_updates", "recommended_agent", "global_step"):
        assert sa[key] == sb[key], key
    # every full rollout updated its own agent once and the two others once each
    own, shared = sa["agent_updates"], sa["agent_shared_updates"]
    assert sum(own) >= 6 and min(own) >= 1
    assert shared == [sum(own) - k for k in own]
    assert len(ta["agents/1/shared/updates"]) == shared[1]
    ratios = [v for _, v in ta["agents/2/shared/mean_truncated_ratio"]]
    assert all(0.0 < r <= 1.0 for r in ratios) and min(ratios) < 1.0


@pytest.mark.parametrize("share_from, learned", [("all", [0, 1, 1]), ("better", [0, 0, 1])])
def test_share_from_better_updates_only_the_agents_behind_the_collector(tmp_path, share_from, learned):
    """Agent 0 plays real Hopper episodes to its first full rollout; agent 1's last episodes are far
    above its, agent 2's far below: with --share-from better only agent 2 learns from the rollout."""
    os.chdir(tmp_path)  # MuJoCo's log file
    import ppo_mujoco_modsel as ppo
    import ppo_sharing
    import torch
    from torch.utils.tensorboard import SummaryWriter

    args, specs = ppo.parse_args(["--env-id", "Hopper-v4", "--learning-rates", "3e-4", "1e-3", "1e-4", "--num-steps",
                                  "256", "--num-minibatches", "4", "--update-epochs", "1", "--no-shared-policy",
                                  "--share-rollouts", "--share-from", share_from])
    agents = [ppo.PPOBaseAgent(i, spec[2], torch.device("cpu")) for i, spec in enumerate(specs)]
    share = ppo_sharing.SharedRollouts(agents, lambda i: True)
    assert ppo_sharing.recent_level(agents[0]) == -np.inf  # before its first episode
    agents[1].recent_returns, agents[2].recent_returns = [1e6], [-1e6]
    writer = SummaryWriter(str(tmp_path / "tb"))
    steps, returns = 0, []
    while agents[0].updates == 0:
        finished, episodic_return, _, taken = agents[0].play_round(steps, 1000, writer, lambda s: None)
        steps += taken
        returns.append(episodic_return)
    writer.close()
    assert [a.shared_updates for a in agents] == learned and not share.failures()
    # the level is the mean of the collector's last ten finished episodes, as the loop saw them
    assert agents[0].recent_returns == returns[-ppo_sharing.RECENT_EPISODES:] and len(returns) > 1
    state = agents[0].checkpoint_state()
    fresh = ppo.PPOBaseAgent(0, specs[0][2], torch.device("cpu"))
    ppo_sharing.SharedRollouts([fresh], lambda i: True)
    fresh.restore(state)
    assert fresh.recent_returns == agents[0].recent_returns


def test_an_agent_that_diverges_on_anothers_rollout_is_retired(tmp_path):
    """Agent 1 (lr = 50) never plays; it diverges on agent 0's first rollout and is retired then."""
    proc = run("ppo_mujoco_modsel.py", ["--env-id", "Hopper-v4", "--learning-rates", "3e-4", "50", "--num-steps",
                                        "256", "--num-minibatches", "4", "--total-timesteps", "3000",
                                        "--no-shared-policy", "--share-rollouts", "--selector", "fixed", "--fixed-agent", "0",
                                        "--run-name", "r"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary, rounds, _ = read_run(tmp_path, "r")
    (retired,) = summary["retired"]
    assert retired["agent"] == 1 and "on agent 0's rollout" in retired["reason"]
    assert summary["agents"][1]["steps"] == 0 and summary["agent_shared_updates"][1] == 0
    assert summary["global_step"] == 3000 and summary["recommended_agent"] == 0
    assert sum(1 for line in proc.stderr.splitlines() if line.startswith("warning: agent 1")) == 1


# ---------------------------------------------------------------------------------------
# DQN --share-replay


DQN_SMALL = ["--total-timesteps", "1200", "--architectures", "tiny", "tiny", "--buffer-size", "900",
             "--learning-starts", "150", "--batch-size", "8", "--target-network-frequency", "100",
             "--torch-threads", "1", "--selector", "fixed", "--fixed-agent", "0"]


@pytest.mark.parametrize("mode", ["acting", "all"])
def test_a_shared_memory_holds_every_game_once(tmp_path, mode):
    proc = run("dqn_atari_modsel.py", [*DQN_SMALL, "--share-replay", "--train-agents", mode, "--run-name", mode],
               tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary, _, scalars = read_run(tmp_path, mode)
    assert summary["replay_memories"] == 1 and summary["train_agents"] == mode
    assert summary["replay_transitions"] == [900]  # 1,200 steps into a 900-transition ring
    assert summary["agents"][1]["steps"] == 0  # agent 1 never played
    played_updates = len([s for s in range(151, 1200) if s % 4 == 0])  # every 4th step past the start
    assert summary["agent_updates"][0] == played_updates
    if mode == "all":  # the agent that never played learned as much, on the run's steps
        assert summary["agent_updates"][1] == played_updates
        assert summary["agent_target_updates"][1] == summary["agent_target_updates"][0] > 0
        assert "agents/1/losses/td_loss" in scalars
    else:
        assert summary["agent_updates"][1] == 0 and "agents/1/losses/td_loss" not in scalars


def test_the_shared_memory_is_one_agents_worth(tmp_path):
    """Independent agents (--no-share-replay) keep a memory each; the default shared one is counted once."""
    small = ["--total-timesteps", "600", "--architectures", "tiny", "tiny", "--buffer-size", "450", "--learning-starts",
             "100", "--batch-size", "8", "--torch-threads", "1", "--selector", "round_robin"]
    for name, flags in {"own": ["--no-share-replay"], "shared": []}.items():
        proc = run("dqn_atari_modsel.py", [*small, *flags, "--run-name", name], tmp_path)
        assert proc.returncode == 0, proc.stderr[-3000:]
    own, _, _ = read_run(tmp_path, "own")
    shared, _, _ = read_run(tmp_path, "shared")
    assert own["replay_memories"] == 2 and len(own["replay_bytes"]) == 2
    assert own["replay_transitions"] == [min(450, a["steps"]) for a in own["agents"]]
    assert shared["replay_transitions"] == [450]  # 600 steps of both agents into one ring of 450
    bpt = own["bytes_per_transition"]
    # the preflight's worst case: two memories of 450 can hold the whole budget, one cannot
    assert own["replay_worst_case_bytes"] == 600 * bpt and shared["replay_worst_case_bytes"] == 450 * bpt
    assert shared["replay_bytes"][0] < sum(own["replay_bytes"])


@pytest.mark.parametrize("flags, message", [
    (["--train-agents", "everyone"], "unknown --train-agents 'everyone'; valid: acting, all"),
    (["--no-share-replay", "--train-agents", "all"], "--train-agents all needs the shared memory: drop --no-share-replay"),
    (["--agents", "architecture=tiny,buffer_size=500", "architecture=tiny"],
     "agent 0 (tiny,buffer=500) sets its own buffer_size; drop it from --agents, or give --no-share-replay"),
])
def test_sharing_flags_that_cannot_run_give_one_line(tmp_path, capsys, flags, message):
    import dqn_atari_modsel as dqn

    with pytest.raises(SystemExit) as exc:
        dqn.main(["--total-timesteps", "500", "--runs-dir", str(tmp_path), "--no-progress", *flags])
    assert exc.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(errors) == 1 and message in errors[0], errors
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize("flags, message", [
    (["--share-correction", "importance"],
     "error: unknown --share-correction 'importance'; valid: behaviour, dual_clip, decoupled"),
    (["--share-epochs", "0"], "error: --share-epochs must be positive, got 0"),
    (["--share-from", "best"], "error: unknown --share-from 'best'; valid: all, better"),
    (["--share-correction", "dual_clip", "--share-dual-clip", "1.1"],
     "error: --share-dual-clip must exceed 1 + agent 0's clip_coef (1.2), got 1.1"),
])
def test_bad_sharing_flags_give_one_line(tmp_path, capsys, flags, message):
    import ppo_mujoco_modsel as ppo

    with pytest.raises(SystemExit) as exc:
        ppo.main(["--no-shared-policy", "--share-rollouts", "--runs-dir", str(tmp_path), "--no-progress", *flags])
    assert exc.value.code == 2
    assert [line for line in capsys.readouterr().err.splitlines() if line.strip()] == [message]
    assert not os.listdir(tmp_path)
