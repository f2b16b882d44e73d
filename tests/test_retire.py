"""A base agent that fails is retired and the run goes on (selection_loop, model_selectors).

Selector behaviour is tested on synthetic rewards; the end-to-end runs use real Hopper-v4 and
Breakout with a learning rate that really diverges, and read rounds.csv, TensorBoard and
summary.json back.
"""

from __future__ import annotations

import csv
import glob
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from model_selectors import SELECTORS, make_selector  # noqa: E402
from command_line import NO_AGENT_LEFT_EXIT  # noqa: E402

ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")

PARAMS = {"corral": {"horizon": 400}, "successive_halving": {"horizon": 400}, "trend_halving": {"horizon": 400}}


def drive(selector, rounds: int, retire_at: int | None, agent: int, means=(0.8, 0.5, 0.3), seed: int = 0):
    """Play `rounds` rounds with Bernoulli-ish rewards, retiring `agent` before round `retire_at`."""
    rng = np.random.default_rng(seed)
    picks = []
    for t in range(rounds):
        if t == retire_at:
            selector.retire(agent)
        selector.set_progress(t / rounds)
        i = selector.sample()
        picks.append(i)
        selector.update(i, float(np.clip(means[i] + 0.1 * rng.standard_normal(), 0, 1)))
    return picks


@pytest.mark.parametrize("name", [n for n in SELECTORS if n != "fixed"])
def test_every_selector_never_samples_a_retired_agent(name):
    # agent 0 is the best one, so that a selector left alone would keep playing it
    selector = make_selector(name, 3, seed=1, **PARAMS.get(name, {}))
    picks = drive(selector, 400, retire_at=100, agent=0)
    assert 0 in picks[:100]
    assert 0 not in picks[100:]
    assert set(picks[100:]) <= {1, 2} and len(picks[100:]) == 300
    assert selector.recommend() in (1, 2)
    assert selector.available().tolist() == [False, True, True]
    # a checkpoint keeps the retired set, and the restored selector makes the same choices
    clone = make_selector(name, 3, seed=1, **PARAMS.get(name, {}))
    clone.load_state_dict(selector.state_dict())
    assert clone.retired.tolist() == [True, False, False]
    assert drive(clone, 50, None, 0, seed=9) == drive(selector, 50, None, 0, seed=9)


@pytest.mark.parametrize("name", ["corral", "exp3"])
def test_randomised_selectors_renormalise_over_the_rest(name):
    selector = make_selector(name, 4, seed=0, **PARAMS.get(name, {}))
    drive(selector, 40, None, 0, means=(0.8, 0.5, 0.3, 0.2))
    selector.retire(2)
    probs = selector.stats()["prob"]
    assert probs[2] == 0.0 and abs(probs.sum() - 1.0) < 1e-12 and np.all(probs[[0, 1, 3]] > 0)
    drive(selector, 40, None, 0, means=(0.8, 0.5, 0.3, 0.2))
    assert selector.stats()["prob"][2] == 0.0


def test_retiring_the_last_survivor_of_successive_halving_hands_on():
    selector = make_selector("successive_halving", 3, seed=0, horizon=300)
    drive(selector, 250, None, 0)  # by now the last rung: one survivor
    (survivor,) = np.flatnonzero(selector.active)
    selector.retire(int(survivor))
    picks = drive(selector, 30, None, 0)
    assert int(survivor) not in picks and len(set(picks)) == 1


def test_fixed_on_a_retired_agent_has_nothing_left():
    selector = make_selector("fixed", 3, agent=1)
    selector.retire(0)
    assert selector.available().tolist() == [False, True, False] and selector.sample() == 1
    selector.retire(1)
    assert not selector.available().any()
    with pytest.raises(ValueError, match="retired"):
        selector.sample()


def test_budgeted_d3rb_recommits_when_its_committed_agent_fails():
    selector = make_selector("d3rb_budget", 3, seed=0)
    drive(selector, 400, None, 0)
    committed = selector.committed
    assert committed == 0 and selector.phase() == "commit"
    selector.retire(committed)
    picks = drive(selector, 20, None, 0)
    assert committed not in picks and selector.recommend() == picks[-1]


# ---------------------------------------------------------------------------------------
# real runs


def run(script: str, args: list[str], runs_dir, timeout: int = 600) -> subprocess.CompletedProcess:
    cmd = [sys.executable, os.path.join(ROOT, script), "--runs-dir", str(runs_dir), "--no-cuda", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=str(runs_dir))


def read_run(runs_dir):
    (run_dir,) = glob.glob(os.path.join(str(runs_dir), "*", ""))
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(run_dir, "rounds.csv")) as f:
        rounds = list(csv.DictReader(f))
    acc = ea.EventAccumulator(run_dir, size_guidance={ea.SCALARS: 0, ea.TENSORS: 0})
    acc.Reload()
    scalars = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
    texts = {tag: [t.tensor_proto.string_val[0].decode() for t in acc.Tensors(tag)] for tag in acc.Tags()["tensors"]}
    return summary, rounds, scalars, texts


def check_retired_run(summary, rounds, scalars, texts, stderr, agent: int, budget: int, num_agents: int):
    (retired,) = summary["retired"]
    assert retired["agent"] == agent and retired["reason"]
    step = retired["step"]
    # one warning line naming the agent's label, the step and the reason
    warnings = [line for line in stderr.splitlines() if line.startswith("warning: agent")]
    assert len(warnings) == 1
    assert retired["label"] in warnings[0] and f"{step:,}" in warnings[0] and retired["reason"] in warnings[0]
    assert summary["agents"][agent]["retired"] and not any(
        a["retired"] for a in summary["agents"] if a["index"] != agent)
    # the budget is spent, the failed agent's steps included, and the others played to the end
    assert sum(a["steps"] for a in summary["agents"]) == summary["global_step"] == budget
    assert summary["recommended_agent"] not in (None, agent)
    assert all(int(r["agent"]) != agent for r in rounds if int(r["global_step"]) > step)
    assert any(int(r["agent"]) != agent for r in rounds)
    # rounds.csv, TensorBoard and summary.json agree, round for round
    assert len(rounds) == summary["rounds"] == len(scalars["charts/episodic_return"])
    assert [int(r["global_step"]) for r in rounds] == [s for s, _ in scalars["charts/episodic_return"]]
    assert scalars[f"selector/retired/{agent}"] == [(step, 1.0)]
    assert f"selector/retired/{1 - agent if num_agents == 2 else (agent + 1) % num_agents}" not in scalars
    (text,) = texts["selector/retired/text_summary"]
    assert f"agent {agent}" in text and retired["reason"] in text


def test_ppo_diverging_rate_is_retired_and_the_run_finishes(tmp_path):
    budget = 12_000
    proc = run("ppo_mujoco_modsel.py", ["--env-id", "Hopper-v4", "--learning-rates", "50", "3e-4", "1e-4",
                                        "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2",
                                        "--total-timesteps", str(budget), "--save-model"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary, rounds, scalars, texts = read_run(tmp_path)
    check_retired_run(summary, rounds, scalars, texts, proc.stderr, agent=0, budget=budget, num_agents=3)
    # the healthy agents' updates went on after the failure
    assert min(summary["agent_updates"][1:]) >= 10
    assert "retired at step" in proc.stdout  # the closing progress line says so
    # the recommended agent saved alone is a healthy one
    import torch

    saved = torch.load(os.path.join(os.path.dirname(glob.glob(str(tmp_path / "*" / "summary.json"))[0]),
                                    "recommended_agent.cleanrl_model"), weights_only=False)
    assert saved["label"] != "lr=50"
    assert all(torch.isfinite(v).all() for v in saved["model"].values())


@pytest.mark.parametrize("memory", [[], ["--no-share-replay"]])  # the default shared memory, and one per agent
def test_dqn_diverging_agent_is_retired_not_left_playing(tmp_path, memory):
    budget = 1500
    proc = run("dqn_atari_modsel.py", ["--agents", "architecture=tiny,learning_rate=1e6", "architecture=tiny",
                                       "--total-timesteps", str(budget), "--learning-starts", "150",
                                       "--buffer-size", "1500", "--torch-threads", "1", "--batch-size", "8",
                                       "--no-progress", *memory], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary, rounds, scalars, texts = read_run(tmp_path)
    check_retired_run(summary, rounds, scalars, texts, proc.stderr, agent=0, budget=budget, num_agents=2)
    assert "non-finite" in summary["retired"][0]["reason"]
    # it was caught within a game of its learning start, not left to play out the budget
    assert summary["agents"][0]["steps"] < 750


def test_every_agent_failed_writes_the_summary_and_exits_3(tmp_path):
    proc = run("ppo_mujoco_modsel.py", ["--env-id", "Hopper-v4", "--learning-rates", "50", "80", "--num-steps",
                                        "256", "--num-minibatches", "4", "--total-timesteps", "20000"], tmp_path)
    assert proc.returncode == NO_AGENT_LEFT_EXIT == 3, proc.stderr[-2000:]
    (done,) = [line for line in proc.stdout.splitlines() if line.startswith("done:")]
    assert "no agent to recommend" in done and "None" not in done
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "no agent left" in errors[0]
    assert "agent 0 (lr=50)" in errors[0] and "agent 1 (lr=80)" in errors[0]
    assert "Traceback" not in proc.stderr
    summary, rounds, scalars, texts = read_run(tmp_path)
    assert [r["agent"] for r in summary["retired"]] in ([0, 1], [1, 0])
    assert summary["recommended_agent"] is None and summary["global_step"] < 20000
    assert len(rounds) == summary["rounds"] == len(scalars.get("charts/episodic_return", []))
    assert {"selector/retired/0", "selector/retired/1"} <= scalars.keys()
