#!/usr/bin/env python3
"""Where --bf16's gain goes inside a DQN run.

Inside real Breakout play (DQNBaseAgent.play_round): one nature agent's gradient steps, and
everything else per step; 3,000 agent steps, learning from step 500, 2 torch threads:

    python scripts/bench_bf16_probe.py fp32 floor      # epsilon at its floor: the network acts every step
    python scripts/bench_bf16_probe.py bf16 start      # from the agent's first step (epsilon 1)

On a trained network: the median of 60 gradient steps (batch 32, 2 threads) of a saved nature
agent (its weights, target and Adam state from a --save-model run), with IEEE denormals or with
denormals flushed to zero (FTZ/DAZ, set before torch starts its threads, as --bf16 does):

    python scripts/bench_bf16_probe.py trained RUN_DIR/recommended_agent.cleanrl_model bf16 ftz

Each call is one fresh process.
"""

from __future__ import annotations

import sys
import time


def trained(model_path: str, precision: str, denormals: str) -> None:
    import numpy as np
    import torch

    if denormals == "ftz":
        torch.set_flush_denormal(True)
    import dqn_atari_modsel as dqn

    torch.set_num_threads(2)
    saved = torch.load(model_path, weights_only=False)
    argv = ["--architectures", saved["architecture"], "--no-cuda", "--buffer-size", "2000"]
    _, specs = dqn.parse_args(argv + (["--bf16"] if precision == "bf16" else []))
    agent = dqn.DQNBaseAgent(0, specs[0][2], torch.device("cpu"), 4)
    agent.load_networks(saved["model"], saved["target"], saved["optimizer"])
    rng = np.random.default_rng(0)
    agent.rb.start_episode(rng.integers(0, 255, (84, 84), dtype=np.uint8))
    for _ in range(1500):
        agent.rb.add(rng.integers(0, 255, (84, 84), dtype=np.uint8), int(rng.integers(4)), 0.0, False, False)

    class NoWriter:
        def add_scalar(self, *args, **kwargs):
            pass

    times = []
    for i in range(65):
        t0 = time.perf_counter()
        agent.gradient_step(0, NoWriter(), log=False)
        if i >= 5:
            times.append(time.perf_counter() - t0)
    print(f"trained {saved['architecture']} ({saved['steps']:,} steps), {precision}, {denormals}: gradient step "
          f"{1000 * float(np.median(times)):.1f} ms (median of 60, 2 threads)")
    agent.env.close()


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "trained" and sys.argv[3] in ("fp32", "bf16") \
            and sys.argv[4] in ("ieee", "ftz"):
        return trained(*sys.argv[2:])
    if len(sys.argv) != 3 or sys.argv[1] not in ("fp32", "bf16") or sys.argv[2] not in ("floor", "start"):
        sys.exit("usage: bench_bf16_probe.py fp32|bf16 floor|start, or bench_bf16_probe.py trained MODEL fp32|bf16 ieee|ftz")
    import torch

    import dqn_atari_modsel as dqn

    torch.set_num_threads(2)
    bf16, floor = sys.argv[1] == "bf16", sys.argv[2] == "floor"

    class NoWriter:
        def add_scalar(self, *args, **kwargs):
            pass

    argv = ["--architectures", "nature", "--no-cuda", "--buffer-size", "6000", "--learning-starts", "500",
            "--total-timesteps", "30000"] + (["--bf16"] if bf16 else [])
    _, specs = dqn.parse_args(argv)
    agent = dqn.DQNBaseAgent(0, specs[0][2], torch.device("cpu"), 4)
    if floor:  # pretend the agent is past its exploration: it acts greedily, learning 500 steps on
        agent.steps = 20000
        agent.args.learning_starts = 20500
    spent, calls, step = [0.0], [0], agent.gradient_step

    def timed_step(*args, **kwargs):
        t0 = time.perf_counter()
        step(*args, **kwargs)
        spent[0] += time.perf_counter() - t0
        calls[0] += 1

    agent.gradient_step = timed_step
    steps, t0 = 0, time.perf_counter()
    while steps < 3000:
        steps += agent.play_round(0, 3000 - steps, NoWriter(), lambda step: None)[3]
    wall = time.perf_counter() - t0
    print(f"{sys.argv[1]} {sys.argv[2]}: {steps / wall:.0f} SPS; gradient_step() {1000 * spent[0] / max(calls[0], 1):.1f} ms "
          f"x {calls[0]}; everything else {1000 * (wall - spent[0]) / steps:.2f} ms per step")
    agent.env.close()


if __name__ == "__main__":
    main()
