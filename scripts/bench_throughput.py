"""Throughput of the experiment scripts on this machine: the PPO part, the DQN part, or both.

    python scripts/bench_throughput.py [--part ppo|dqn|all] [options of that part ...]

Each part lives in its own file (`bench_throughput_ppo.py`, `bench_throughput_dqn.py`), which
can also be run directly; `--help` after `--part X` shows that part's options.
"""

import importlib
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

PARTS = ("ppo", "dqn")


def main() -> None:
    argv = sys.argv[1:]
    part = "all"
    if "--part" in argv:
        at = argv.index("--part")
        if at + 1 >= len(argv):
            sys.exit("error: --part needs a value: ppo, dqn or all")
        part = argv[at + 1]
        del argv[at:at + 2]
    if part not in (*PARTS, "all"):
        sys.exit(f"error: unknown --part {part!r}; valid: ppo, dqn, all")
    if argv and part == "all":
        sys.exit("error: options go to one part; give --part ppo or --part dqn with them")
    for name in PARTS if part == "all" else (part,):
        module = importlib.import_module(f"bench_throughput_{name}")
        sys.argv = [f"bench_throughput_{name}.py", *argv]
        module.main()


if __name__ == "__main__":
    main()
