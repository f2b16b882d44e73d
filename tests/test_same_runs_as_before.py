"""The restructured scripts give the same runs as before the restructuring, on CPU, seed for seed.

tests/golden/*_before_<cpu>.json were written by the scripts at the commit named in each file (the
last one before the shared flags, the selection loop module and the one-scale normalisation), from
the TensorBoard events of the command in the file. The paper's normalisation is now
`--return-normalization arrival`; everything else is the same command.

PyTorch's CPU kernels round differently on different instruction sets, so a golden is recorded per
CPU capability (torch.backends.cpu.get_cpu_capability(): AVX512, AVX2) with
scripts/record_golden_runs.py, and the test compares bit for bit against this machine's.
"""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN = os.path.join(ROOT, "tests", "golden")


def _scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    return lambda tag: [[e.step, e.value] for e in acc.Scalars(tag)]


@pytest.mark.parametrize("name", ["ppo", "dqn"])
def test_same_command_same_run_as_before(name, tmp_path):
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    path = os.path.join(GOLDEN, f"{name}_before_{capability.lower()}.json")
    if not os.path.exists(path):
        recorded = sorted(f.split("_before_")[1][:-5].upper() for f in os.listdir(GOLDEN) if f.startswith(f"{name}_before_"))
        pytest.skip(f"no {name} golden run for CPU capability {capability} (recorded: {', '.join(recorded)}); "
                    f"record one with scripts/record_golden_runs.py")
    with open(path) as f:
        before = json.load(f)
    assert before["cpu_capability"] == capability
    argv = [*before["argv"], "--return-normalization", "arrival", "--runs-dir", str(tmp_path / "runs")]
    proc = subprocess.run([sys.executable, os.path.join(ROOT, before["script"]), *argv], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (run_name,) = os.listdir(tmp_path / "runs")
    get = _scalars(str(tmp_path / "runs" / run_name))
    assert len(before["agent"]) > 5 and len(before["loss"]) >= 3
    assert get("selector/agent") == before["agent"]
    assert get("charts/episodic_return") == before["episodic_return"]
    assert get(before["loss_tag"]) == before["loss"]
