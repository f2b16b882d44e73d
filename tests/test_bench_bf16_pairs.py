"""scripts/bench_throughput_dqn.py --bf16-pairs: float32 and --bf16 alternately, ratios per pair."""

from __future__ import annotations

import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import bench_throughput_dqn as bench  # noqa: E402


def test_pairs_alternate_and_give_each_pairs_ratio(tmp_path, monkeypatch, capsys):
    order = []
    walls = iter([100.0, 60.0, 80.0, 60.0, 120.0, 60.0])  # float32, bf16, float32, bf16, ...

    def fake_run(label, extra, opts, runs_dir):
        order.append(("bf16" if "--bf16" in extra else "float32", extra[extra.index("--total-timesteps") + 1]))
        return {"wall_time_s": next(walls), "sps": 1.0, "_load_before": "0.00 0.00 0.00"}

    monkeypatch.setattr(bench, "run_script", fake_run)
    out_json = tmp_path / "pairs.json"
    out = bench.main(["--steps", "600", "--bf16-pairs", "3", "--torch-threads", "1", "--json", str(out_json)])
    assert order == [("float32", "600"), ("bf16", "600")] * 3
    assert [round(p["ratio"], 3) for p in out["pairs"]] == [0.6, 0.75, 0.5]
    assert (out["ratio_median"], out["ratio_min"], out["ratio_max"]) == (0.6, 0.5, 0.75)
    saved = json.loads(out_json.read_text())
    assert saved["ratio_median"] == 0.6 and "family" in saved["cpu"] and saved["cpus"] == os.cpu_count()
    printed = capsys.readouterr().out
    assert "| 2 | 80.0 | 60.0 | 0.75 |" in printed and "median 0.60, range 0.50-0.75 over 3 pairs" in printed
