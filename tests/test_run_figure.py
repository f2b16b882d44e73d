"""scripts/plot_results.py --run: one run beside its candidates' solo runs (the README's figure)."""

from __future__ import annotations

import csv
import gzip
import json
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import plot_results  # noqa: E402

LABELS = ["lr=0.001", "lr=0.0001"]


def write_run(folder, labels=LABELS, recommended=1):
    folder.mkdir()
    with open(folder / "rounds.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["round", "global_step", "agent", "episodic_return", "episodic_length", "normalized_return"])
        step = 0
        for k in range(40):
            step += 25
            writer.writerow([k + 1, step, k % 2 if k < 20 else recommended, float(k), 25, 0.5])
    summary = {"agent_labels": labels, "selector": "trend_halving", "recommended_agent": recommended,
               "args": {"env_id": "Pusher-v5", "seed": 3}}
    (folder / "summary.json").write_text(json.dumps(summary))


def write_traces(folder, labels=LABELS):
    folder.mkdir()
    for i in range(len(labels)):
        with gzip.open(folder / f"solo{i}.csv.gz", "wt") as f:
            f.write("# " + json.dumps({"agents": labels, "total_timesteps": 1000, "extra_flags": []}) + "\n")
            f.write("episodic_return,episodic_length\n")
            for k in range(40):
                f.write(f"{k * (i + 1)},25\n")


def test_one_run_beside_its_solo_runs(tmp_path, capsys):
    write_run(tmp_path / "run")
    write_traces(tmp_path / "traces")
    out = tmp_path / "figure" / "run.png"
    assert plot_results.main(["--run", str(tmp_path / "run"), "--solo-traces", str(tmp_path / "traces"),
                              "--out", str(out), "--smooth", "5", "--dpi", "60"]) == 0
    assert out.stat().st_size > 5_000 and f"wrote {out}" in capsys.readouterr().out
    # without traces: the run alone, next to its rounds
    assert plot_results.main(["--run", str(tmp_path / "run"), "--dpi", "60"]) == 0
    assert (tmp_path / "run" / "run_and_solo.png").stat().st_size > 3_000


def test_traces_of_other_agents_and_a_folder_without_rounds_are_refused(tmp_path, capsys):
    write_run(tmp_path / "run")
    write_traces(tmp_path / "traces", labels=["lr=0.01", "lr=0.0001"])
    with pytest.raises(SystemExit) as stop:
        plot_results.main(["--run", str(tmp_path / "run"), "--solo-traces", str(tmp_path / "traces")])
    assert stop.value.code == 2 and "was made with agents" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        plot_results.main(["--run", str(tmp_path / "empty")])
    assert "needs rounds.csv" in capsys.readouterr().err
    # one file per agent, each the solo run of the run's agent in its place
    data = os.path.join(ROOT, "docs", "figures", "data", "hopper_seed5_default")
    swapped = [os.path.join(ROOT, "benchmark_traces", "alternatives", "Hopper-v4", "seed5", f"solo{k}.csv.gz")
               for k in (1, 0)] + [os.path.join(ROOT, "benchmark_traces", "step_size", "Hopper-v4", "seed5",
                                                "solo2.csv.gz")]
    with pytest.raises(SystemExit):
        plot_results.main(["--run", data, "--solo-trace-files", *swapped])
    assert "is the solo run of lr=0.001,desired_kl=0.01, but the run's agent 0 is" in capsys.readouterr().err


def draw_from_committed_files(tmp_path, data_name: str, seed: int, out_name: str) -> None:
    """plot_results --run on a committed run beside its candidates' committed solo traces."""
    data = os.path.join(ROOT, "docs", "figures", "data", data_name)
    traces = os.path.join(ROOT, "benchmark_traces")
    files = [os.path.join(traces, "alternatives", "Hopper-v4", f"seed{seed}", "solo0.csv.gz"),
             os.path.join(traces, "alternatives", "Hopper-v4", f"seed{seed}", "solo1.csv.gz"),
             os.path.join(traces, "step_size", "Hopper-v4", f"seed{seed}", "solo2.csv.gz")]
    out = tmp_path / out_name
    assert plot_results.main(["--run", data, "--smooth", "20", "--solo-trace-files", *files, "--out", str(out),
                              "--dpi", "40"]) == 0
    assert out.stat().st_size > 10_000
    assert os.path.exists(os.path.join(ROOT, "docs", "figures", out_name))


def test_the_readme_figure_comes_from_committed_files(tmp_path):
    """The README's picture, a run of the default command (--shared-policy), from committed files
    alone, as docs/results.md gives the command."""
    draw_from_committed_files(tmp_path, "hopper_seed1_shared_policy", 1, "shared_policy_hopper.png")
    assert "docs/figures/shared_policy_hopper.png" in open(os.path.join(ROOT, "README.md")).read()
    summary = json.load(open(os.path.join(ROOT, "docs", "figures", "data", "hopper_seed1_shared_policy",
                                          "summary.json")))
    assert summary["args"]["shared_policy"] is True


def test_the_independent_agents_figure_comes_from_committed_files(tmp_path):
    draw_from_committed_files(tmp_path, "hopper_seed5_default", 5, "default_run_hopper.png")
    assert "figures/default_run_hopper.png" in open(os.path.join(ROOT, "docs", "reproducing.md")).read()
