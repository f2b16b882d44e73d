"""--shared-policy: one PPO policy, each candidate an update rule of it. Real MuJoCo runs at tiny
budgets: every candidate's learning traced to the one policy, one candidate giving its solo run
exactly, exact resume after SIGKILL with a diverging candidate retired, and the run's report of
how much of the budget trained the agent it keeps."""

from __future__ import annotations

import csv
import json
import os

import pytest

torch = pytest.importorskip("torch")
ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")

import checkpoints  # noqa: E402
import ppo_mujoco_modsel as ppo  # noqa: E402
from test_checkpoints import kill_resume_and_compare, start, wait_until_frozen  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = ["--env-id", "Pusher-v5", "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2"]


def run(tmp_path, name: str, *flags: str) -> dict:
    ppo.main([*SMALL, "--runs-dir", str(tmp_path), "--run-name", name, "--no-progress", "--no-cuda", *flags])
    return json.loads((tmp_path / name / "summary.json").read_text())


def test_one_candidate_on_a_shared_policy_is_its_solo_run(tmp_path):
    flags = ["--total-timesteps", "3000", "--learning-rates", "3e-4", "--save-model"]
    solo, shared = run(tmp_path, "solo", *flags, "--no-shared-policy"), run(tmp_path, "shared", *flags)
    assert solo["global_step"] == shared["global_step"] == 3000
    assert solo["agent_updates"] == shared["agent_updates"] == [3000 // 256]
    a = torch.load(str(tmp_path / "solo" / "recommended_agent.cleanrl_model"), weights_only=True)
    b = torch.load(str(tmp_path / "shared" / "recommended_agent.cleanrl_model"), weights_only=True)
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])  # the same parameters, bit for bit
    assert torch.equal(a["obs_rms"]["mean"], b["obs_rms"]["mean"])


def test_every_candidate_trains_the_one_policy_on_every_rollout(tmp_path):
    summary = run(tmp_path, "run", "--total-timesteps", "6000", "--shared-policy", "--eval-episodes", "2",
                  "--agents", "learning_rate=0.0003,anneal_lr=True", "learning_rate=0.001,desired_kl=0.01",
                  "learning_rate=0.0001")
    budget, rollout = 6000, 256
    policy_updates = budget // rollout
    assert summary["global_step"] == budget == sum(a["steps"] for a in summary["agents"])
    assert sum(summary["agent_updates"]) == policy_updates  # each rollout trained the policy once, by one rule
    assert summary["agent_learned_steps"] == [policy_updates * rollout] * 3  # every candidate is that policy
    assert summary["kept_agent_learned_share"] == pytest.approx(policy_updates * rollout / budget)
    assert summary["kept_agent_learned_share"] > 0.95
    assert summary["eval"]["episodes"] == 2
    with open(tmp_path / "run" / "rounds.csv") as f:
        rounds = list(csv.DictReader(f))
    played = {int(r["agent"]) for r in rounds}
    assert len(played) >= 2  # the selector chose among the rules
    acc = ea.EventAccumulator(str(tmp_path / "run"), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    shares = [e.value for e in acc.Scalars("charts/learned_share")]
    assert len(shares) == policy_updates and shares[-1] > 0.95
    updates_by_rule = [len(acc.Scalars(f"agents/{i}/updates")) if f"agents/{i}/updates" in acc.Tags()["scalars"]
                       else 0 for i in range(3)]
    assert updates_by_rule == summary["agent_updates"]
    assert [e.value for e in acc.Scalars("charts/kept_agent_learned_share")] == \
        [pytest.approx(summary["kept_agent_learned_share"])]


def test_independent_agents_report_the_share_the_kept_one_learned_from(tmp_path):
    summary = run(tmp_path, "run", "--total-timesteps", "6000", "--learning-rates", "1e-3", "1e-4", "--no-shared-policy")
    kept = summary["recommended_agent"]
    steps = summary["agents"][kept]["steps"]
    assert summary["agent_learned_steps"][kept] == summary["agent_updates"][kept] * 256 <= steps
    assert summary["kept_agent_learned_share"] == pytest.approx(summary["agent_learned_steps"][kept] / 6000)
    assert summary["kept_agent_learned_share"] < 0.8  # two agents split the budget: the tax shows


SHARED_RETIRING = [os.path.join(ROOT, "ppo_mujoco_modsel.py"), *SMALL, "--total-timesteps", "20000",
                   "--learning-rates", "50", "1e-3", "1e-4", "--shared-policy", "--selector", "round_robin"]


def test_a_diverging_rule_is_retired_the_policy_goes_on_and_a_killed_run_resumes_exactly(tmp_path):
    """lr = 50 diverges at its first update: it is retired, the policy goes back to its parameters
    before that update, and a SIGKILL after a later checkpoint resumes to the same run."""
    reference = start(SHARED_RETIRING, tmp_path, "reference")
    killed = start(SHARED_RETIRING, tmp_path, "killed", stop_at=4000)
    wait_until_frozen(killed)
    state, _ = checkpoints.load_checkpoint(str(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME))
    assert state["selector"]["retired"].tolist() == [True, False, False]
    assert "learner" in state["sharing"] and all("adam" in agent for agent in state["agents"])
    kill_resume_and_compare(SHARED_RETIRING, tmp_path, killed, reference)
    summary = json.loads((tmp_path / "killed" / "summary.json").read_text())
    assert [r["agent"] for r in summary["retired"]] == [0] and summary["agent_updates"][0] == 0
    assert summary["global_step"] == 20000 and summary["kept_agent_learned_share"] > 0.9
    # the rollout the diverged update was made on is the only one lost to the policy
    assert sum(summary["agent_updates"]) == 20000 // 256 - 1


def test_the_benchmark_traces_a_real_run_once_and_scores_it_beside_the_single_runs(tmp_path, capsys):
    import shared_policy_benchmark as bench

    args = bench.Args(runs=True, envs=["Pusher-v5"], seeds=[1], total_timesteps=3000, runs_dir=str(tmp_path / "runs"),
                      traces_dir=str(tmp_path / "traces"), out=str(tmp_path / "out.json"))
    bench.main(args)
    figures, rounds = bench.grid.read_run_trace(bench.trace_file(args, "Pusher-v5", 1))
    assert figures["flags"] == bench.SETUPS["shared_policy"] and rounds and rounds[-1]["global_step"] <= 3000
    result = json.loads((tmp_path / "out.json").read_text())
    (cell,) = result["cells"]
    assert set(cell["raw"]) == {"shared policy", *bench.ROWS}
    assert cell["learned_share"] == figures["kept_agent_learned_share"]
    bench.main(args)  # traced already: scored again, not run again
    assert capsys.readouterr().out.count("run(s), 2 at a time") == 1


def test_the_choice_is_scored_against_the_rule_best_alone_and_its_mix_per_quarter():
    import shared_policy_benchmark as bench

    # rule 2 plays every round of the second half, rule 0 ended best alone: a wrong choice
    rounds = [{"global_step": step, "agent": (step // 100) % 3 if step <= 500 else 2} for step in range(100, 1001, 100)]
    scored = bench.choice(rounds, [30.0, 10.0, 20.0], total_timesteps=1000)
    assert (scored["applied_most_late"], scored["best_alone"], scored["right"]) == (2, 0, False)
    assert scored["shortfall"] == pytest.approx(0.5)  # 30 - 20 over the spread 30 - 10
    assert scored["mix_by_quarter"][3] == [0.0, 0.0, 1.0]
    assert sum(scored["mix_by_quarter"][0]) == pytest.approx(1.0)
    assert bench.choice(rounds, [10.0, 10.0, 30.0], total_timesteps=1000)["right"]
