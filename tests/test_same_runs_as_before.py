"""The scripts give the same runs as at the goldens' source commit, seed for seed, on CPU.

tests/golden/{ppo,dqn}_before_<machine>.json hold the TensorBoard scalars that the scripts at the
commit named in each file gave for the command in the file. The paper's normalisation is now
`--return-normalization arrival`; everything else is the same command.

How a run rounds depends on the machine: torch's CPU capability (AVX2, AVX512), and beyond it the
CPU vendor and model (an Intel and an AMD AVX-512 CPU pick different oneDNN kernels) and numpy's
OpenBLAS kernels. Each golden records the fields of tests/machine_kind.py it was made on, and the
test compares bit for bit against a golden whose every field agrees with this machine:
- recorded so far: Intel with AVX512 (a Xeon with AMX), AMD with AVX2, and AMD family 25 model 17
  (Zen 4) with AVX512 and OpenBLAS's SkylakeX kernels;
- on any other machine no golden applies: the test runs the command twice and requires the two
  runs to be identical (determinism), and warns how to record a golden for this machine with
  scripts/record_golden_runs.py.
"""

import json
import os
import subprocess
import sys
import warnings

import pytest

from machine_kind import kind_slug, machine_kind, matches

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN = os.path.join(ROOT, "tests", "golden")


def _scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    return lambda tag: [[e.step, e.value] for e in acc.Scalars(tag)]


def goldens(name: str) -> list[dict]:
    found = []
    for file in sorted(os.listdir(GOLDEN)):
        if file.startswith(f"{name}_before_"):
            with open(os.path.join(GOLDEN, file)) as f:
                found.append({**json.load(f), "file": file})
    return found


# The flags that give today the set-up the goldens' source commit ran by default: the paper's
# independent agents, DQN's with a replay memory each and PPO's with a policy each.
SOURCE_DEFAULTS = {"dqn_atari_modsel.py": ["--no-share-replay"], "ppo_mujoco_modsel.py": ["--no-shared-policy"]}


def run_once(golden: dict, work) -> dict:
    """The golden's command with today's script; the scalars the golden holds."""
    os.makedirs(work)
    argv = [*golden["argv"], *SOURCE_DEFAULTS[golden["script"]], "--return-normalization", "arrival",
            "--runs-dir", str(work / "runs")]
    proc = subprocess.run([sys.executable, os.path.join(ROOT, golden["script"]), *argv], capture_output=True,
                          text=True, timeout=300, cwd=work)
    assert proc.returncode == 0, proc.stderr
    (run_name,) = os.listdir(work / "runs")
    get = _scalars(str(work / "runs" / run_name))
    return {"agent": get("selector/agent"), "episodic_return": get("charts/episodic_return"),
            "loss": get(golden["loss_tag"])}


@pytest.mark.parametrize("name", ["ppo", "dqn"])
def test_same_command_same_run_as_before(name, tmp_path):
    here = machine_kind()
    recorded = goldens(name)
    assert recorded, f"no tests/golden/{name}_before_*.json"
    applying = [g for g in recorded if matches(g["machine"], here)]
    if applying:
        golden = max(applying, key=lambda g: len(g["machine"]))  # the most specific record
        assert len(golden["agent"]) > 5 and len(golden["loss"]) >= 3
        run = run_once(golden, tmp_path / "run")
        assert run["agent"] == golden["agent"], golden["file"]
        assert run["episodic_return"] == golden["episodic_return"], golden["file"]
        assert run["loss"] == golden["loss"], golden["file"]
        return
    # No golden for this machine: the same command twice must give the same run.
    first, second = run_once(recorded[0], tmp_path / "first"), run_once(recorded[0], tmp_path / "second")
    assert len(first["agent"]) > 5 and len(first["loss"]) >= 3
    assert first == second
    warnings.warn(f"no {name} golden run for this machine ({kind_slug(here)}); checked that two runs are identical "
                  f"instead. To compare with the source commit bit for bit here, record one: "
                  f"git worktree add /tmp/golden-source {recorded[0]['source_commit']} && "
                  f"python scripts/record_golden_runs.py /tmp/golden-source")
