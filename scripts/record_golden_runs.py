#!/usr/bin/env python3
"""Record tests/golden/*_before_<cpu>.json for this machine's CPU capability.

tests/test_same_runs_as_before.py checks that today's scripts give, bit for bit, the run that the
scripts gave at the golden's source commit. PyTorch picks its CPU kernels by instruction set
(AVX2, AVX512, ...), and kernels of different instruction sets round differently, so PPO's
returns drift apart within a few updates; a golden holds only for the capability it was recorded
on. To record one for a new capability, check out the source commit and run its scripts:

    git worktree add /tmp/golden-source 315b595
    python scripts/record_golden_runs.py /tmp/golden-source

It runs each golden's command with the source commit's script (in a temporary folder) and
writes tests/golden/{ppo,dqn}_before_<capability>.json with the scalars the test compares.
"""

import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN = os.path.join(ROOT, "tests", "golden")
TAGS = {"agent": "selector/agent", "episodic_return": "charts/episodic_return"}


def scalars(run_dir: str, tag: str) -> list[list[float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    return [[e.step, e.value] for e in acc.Scalars(tag)]


def main() -> None:
    if len(sys.argv) != 2 or not os.path.isdir(sys.argv[1]):
        sys.exit("usage: python scripts/record_golden_runs.py SOURCE_CHECKOUT (a checkout of the goldens' source commit)")
    import torch

    source, capability = sys.argv[1], torch.backends.cpu.get_cpu_capability()
    for name in ("ppo", "dqn"):
        with open(os.path.join(GOLDEN, f"{name}_before_avx512.json")) as f:  # the first recorded: its command
            before = json.load(f)
        head = subprocess.run(["git", "-C", source, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout
        if not head.strip() or not before["source_commit"].startswith(head.strip()[:7]):
            sys.exit(f"{source} is at {head.strip() or 'no commit'}, but the goldens come from {before['source_commit']}")
        with tempfile.TemporaryDirectory() as work:  # MuJoCo writes its log into the working directory
            proc = subprocess.run([sys.executable, os.path.join(source, before["script"]), *before["argv"]],
                                  capture_output=True, text=True, cwd=work)
            if proc.returncode != 0:
                sys.exit(f"{name}: the source commit's script failed:\n{proc.stderr[-2000:]}")
            (run_name,) = os.listdir(os.path.join(work, "runs"))
            run_dir = os.path.join(work, "runs", run_name)
            golden = {**before, "cpu_capability": capability, "loss": scalars(run_dir, before["loss_tag"]),
                      **{key: scalars(run_dir, tag) for key, tag in TAGS.items()}}
        out = os.path.join(GOLDEN, f"{name}_before_{capability.lower()}.json")
        with open(out, "w") as f:
            json.dump(golden, f)
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
