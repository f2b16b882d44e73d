#!/usr/bin/env python3
"""Where --bf16's gain goes inside a DQN run: times one nature agent's gradient steps inside
real Breakout play (DQNBaseAgent.play_round), and everything else per step.

    python scripts/bench_bf16_probe.py fp32 floor      # epsilon at its floor: the network acts every step
    python scripts/bench_bf16_probe.py bf16 start      # from the agent's first step (epsilon 1)

Each call is one fresh process, 3,000 agent steps, learning from step 500, 2 torch threads.
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> None:
    if len(sys.argv) != 3 or sys.argv[1] not in ("fp32", "bf16") or sys.argv[2] not in ("floor", "start"):
        sys.exit("usage: bench_bf16_probe.py fp32|bf16 floor|start")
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
    spent, calls, train = [0.0], [0], agent.train

    def timed_train(*args, **kwargs):
        t0 = time.perf_counter()
        train(*args, **kwargs)
        spent[0] += time.perf_counter() - t0
        calls[0] += 1

    agent.train = timed_train
    steps, t0 = 0, time.perf_counter()
    while steps < 3000:
        steps += agent.play_round(0, 3000 - steps, NoWriter(), lambda step: None)[3]
    wall = time.perf_counter() - t0
    print(f"{sys.argv[1]} {sys.argv[2]}: {steps / wall:.0f} SPS; train() {1000 * spent[0] / max(calls[0], 1):.1f} ms "
          f"x {calls[0]}; everything else {1000 * (wall - spent[0]) / steps:.2f} ms per step")
    agent.env.close()


if __name__ == "__main__":
    main()
