"""What a checkpoint costs: its size, write and read speed, and its share of wall time at the
default --checkpoint-every interval, for the two scripts' agents as they are at run time.

- DQN: M agents (Breakout, the Nature network) whose replay memories each hold N transitions.
  Filling them by playing would take an hour here, so each memory is filled with real game
  frames recorded from a short random-play session, cycled; a checkpoint's size and write
  time do not depend on what the frames show.
- PPO: M agents on a MuJoCo env after a few real episodes each (the rollout buffer part full).

Each checkpoint goes through the scripts' own path (`checkpoint_state()` of every agent,
`checkpoints.save_checkpoint`, fsync, rename) into --dir, is read back with its checksums
verified, and is deleted. Prints one table row per measurement.

    python scripts/bench_checkpoints.py                      # DQN M=3 x 100k, PPO M=5
    python scripts/bench_checkpoints.py --dqn-transitions 1000000 --repeats 1
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import torch  # noqa: E402

import checkpoints  # noqa: E402

DEFAULT_INTERVAL_S = 600.0


def time_checkpoint(folder: str, state: dict, repeats: int) -> dict:
    writes, reads, size = [], [], 0
    for _ in range(repeats):
        size, seconds = checkpoints.save_checkpoint(folder, state, {"round": 0, "global_step": 0})
        writes.append(seconds)
        t0 = time.perf_counter()
        checkpoints.load_checkpoint(os.path.join(folder, checkpoints.CHECKPOINT_NAME))
        reads.append(time.perf_counter() - t0)
    for name in (checkpoints.CHECKPOINT_NAME, checkpoints.PREVIOUS_NAME):
        if os.path.exists(os.path.join(folder, name)):
            os.remove(os.path.join(folder, name))
    write, read = statistics.median(writes), statistics.median(reads)
    return {"bytes": size, "write_s": write, "read_s": read, "write_mb_s": size / 1e6 / write,
            "read_mb_s": size / 1e6 / read, "share_of_default_interval": write / DEFAULT_INTERVAL_S}


def dqn_agents(num_agents: int, transitions: int):
    import dqn_atari_modsel as dqn
    import env_setup

    args = dqn.Args(total_timesteps=10_000_000, buffer_size=transitions, architecture="nature", cuda=False)
    num_actions, _, _ = env_setup.check_game_env(args.env_id)
    agents = [dqn.DQNBaseAgent(i, args, torch.device("cpu"), num_actions) for i in range(num_agents)]
    # A few thousand real frames, from random play.
    env = agents[0].env
    obs, _ = env.reset(seed=0)
    frames = []
    while len(frames) < 4000:
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        frames.append(obs[-1].copy())
        if terminated or truncated:
            obs, _ = env.reset()
    rng = np.random.default_rng(0)
    for agent in agents:
        rb = agent.rb
        rb.start_episode(frames[0])
        for t in range(transitions):
            done = (t + 1) % 1000 == 0
            rb.add(frames[t % len(frames)], int(rng.integers(num_actions)), 0.0, done, False)
            if done:
                rb.start_episode(frames[(t + 1) % len(frames)])
        agent.steps = transitions
    return agents


def ppo_agents(num_agents: int, env_id: str, episodes: int):
    import ppo_command_line
    import ppo_mujoco_modsel as ppo

    args = ppo.Args(env_id=env_id, cuda=False)
    ppo_command_line.check_agent_args(args, None)
    agents = [ppo.PPOBaseAgent(i, args, torch.device("cpu")) for i in range(num_agents)]

    class NoWriter:
        def add_scalar(self, *a, **k):
            pass

    for agent in agents:
        for _ in range(episodes):
            agent.play_round(0, 10_000, NoWriter(), lambda step: None)
    return agents


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dqn-agents", type=int, default=3)
    parser.add_argument("--dqn-transitions", type=int, default=100_000, help="transitions in each replay memory")
    parser.add_argument("--ppo-agents", type=int, default=5)
    parser.add_argument("--ppo-env", default="HalfCheetah-v4")
    parser.add_argument("--ppo-episodes", type=int, default=3, help="real episodes each PPO agent plays first")
    parser.add_argument("--repeats", type=int, default=3, help="checkpoints written per case (the median is shown)")
    parser.add_argument("--dir", default=None, help="where to write (default: a temporary folder in the cwd)")
    parser.add_argument("--skip-dqn", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    folder = args.dir or tempfile.mkdtemp(prefix="bench_checkpoints_", dir=os.getcwd())
    os.makedirs(folder, exist_ok=True)
    rows = []
    try:
        agents = ppo_agents(args.ppo_agents, args.ppo_env, args.ppo_episodes)
        state = {"agents": [a.checkpoint_state() for a in agents], "rng": checkpoints.global_rng_state()}
        rows.append((f"PPO {args.ppo_env}, M={args.ppo_agents}", time_checkpoint(folder, state, args.repeats)))
        del agents, state
        if not args.skip_dqn:
            agents = dqn_agents(args.dqn_agents, args.dqn_transitions)
            state = {"agents": [a.checkpoint_state() for a in agents], "rng": checkpoints.global_rng_state()}
            rows.append((f"DQN Breakout nature, M={args.dqn_agents} x {args.dqn_transitions:,} transitions",
                         time_checkpoint(folder, state, args.repeats)))
    finally:
        if args.dir is None:
            shutil.rmtree(folder, ignore_errors=True)
    print("| checkpoint | size | write | write speed | read + verify | write / 600 s |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, r in rows:
        print(f"| {name} | {r['bytes'] / 1e6:,.1f} MB | {r['write_s']:.2f} s | {r['write_mb_s']:,.0f} MB/s | "
              f"{r['read_s']:.2f} s ({r['read_mb_s']:,.0f} MB/s) | {100 * r['share_of_default_interval']:.3f}% |")


if __name__ == "__main__":
    main()
