"""--selector holdout: each update's rule chosen on a held-out part of the same rollout. Real
MuJoCo runs at tiny budgets: the rule applied is the one the recorded evidence says, the KL
bound is kept, the held-out steps do not train the policy, a rule that diverges in the
comparison is retired while the policy goes on, a killed run resumes exactly, and the flags
that cannot be served are refused in one line."""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")

import checkpoints  # noqa: E402
import dqn_atari_modsel as dqn  # noqa: E402
import ppo_mujoco_modsel as ppo  # noqa: E402
from model_selectors import HeldOutChoice, make_selector  # noqa: E402
from command_line import ConfigurationError  # noqa: E402
from test_checkpoints import kill_resume_and_compare, start, wait_until_frozen  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = ["--env-id", "Pusher-v5", "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2"]
ROLLOUT = 256
HELD = ROLLOUT * 8 // 32  # the default --holdout-share, 0.25, of 32 blocks


def run(tmp_path, name: str, *flags: str) -> dict:
    ppo.main([*SMALL, "--runs-dir", str(tmp_path), "--run-name", name, "--no-progress", "--no-cuda",
              "--selector", "holdout", *flags])
    return json.loads((tmp_path / name / "summary.json").read_text())


def test_each_update_applies_the_rule_the_held_out_evidence_favours(tmp_path):
    summary = run(tmp_path, "run", "--total-timesteps", "6000", "--eval-episodes", "2", "--save-model")
    choice = summary["rule_choice"]
    updates = 6000 // ROLLOUT
    assert choice["updates"] == updates == sum(summary["agent_updates"]) == sum(choice["applied"])
    assert choice["applied"] == summary["agent_updates"]
    for decision in choice["decisions"]:
        estimate, kl = decision["estimate"], decision["kl"]
        assert all(e is not None for e in estimate)  # every live rule was compared
        within = [i for i in range(3) if kl[i] <= choice["max_kl"]]
        expected = max(within, key=lambda i: (estimate[i], -i)) if within else min(range(3), key=lambda i: kl[i])
        assert decision["chosen"] == expected
    assert len({d["chosen"] for d in choice["decisions"]}) >= 2  # the evidence moved between rules
    # the held-out steps never train the policy: it learned from the rest of each rollout
    assert summary["agent_learned_steps"] == [updates * (ROLLOUT - HELD)] * 3
    # recommended: the rule applied most over the last half of the decisions
    late = [d["chosen"] for d in choice["decisions"][updates // 2:]]
    assert summary["recommended_agent"] == int(np.argmax(np.bincount(late, minlength=3)))
    assert summary["eval"]["episodes"] == 2
    assert (tmp_path / "run" / "recommended_agent.cleanrl_model").exists()
    told = sum(d["separated"] for d in choice["decisions"])
    assert f"told the applied rule apart from the others in {told} of {updates} updates" in \
        summary["certainty"]["verdict"]
    # each round is one episode (Pusher's are 100 steps), credited to a rule that was applied
    with open(tmp_path / "run" / "rounds.csv") as f:
        rounds = list(csv.DictReader(f))
    assert len(rounds) == 60
    assert {int(r["agent"]) for r in rounds[3:]} <= {d["chosen"] for d in choice["decisions"]}
    acc = ea.EventAccumulator(str(tmp_path / "run"), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    assert [int(e.value) for e in acc.Scalars("rule_choice/chosen")] == [d["chosen"] for d in choice["decisions"]]
    assert [e.value for e in acc.Scalars("rule_choice/1/kl")] == pytest.approx([d["kl"][1] for d in choice["decisions"]])
    assert len(acc.Scalars("rule_choice/separated")) == updates


def test_the_kl_bound_applies_the_smallest_step_when_every_rule_exceeds_it(tmp_path):
    summary = run(tmp_path, "run", "--total-timesteps", "3000", "--holdout-max-kl", "1e-12")
    for decision in summary["rule_choice"]["decisions"]:
        assert decision["chosen"] == int(np.argmin(decision["kl"]))
        assert not decision["separated"]  # only one candidate was within reach: nothing was told apart


def test_the_held_out_share_is_what_the_policy_does_not_learn_from(tmp_path):
    summary = run(tmp_path, "run", "--total-timesteps", "3000", "--holdout-share", "0.5")
    assert summary["rule_choice"]["held_out_share"] == 0.5
    assert summary["agent_learned_steps"][0] == (3000 // ROLLOUT) * ROLLOUT // 2


HOLDOUT_RETIRING = [os.path.join(ROOT, "ppo_mujoco_modsel.py"), *SMALL, "--total-timesteps", "12000",
                    "--learning-rates", "50", "1e-3", "1e-4", "--selector", "holdout"]


def test_a_rule_that_diverges_in_the_comparison_is_retired_and_a_killed_run_resumes_exactly(tmp_path):
    """lr = 50 diverges in the first comparison: it is retired there, no rollout is lost, and a
    SIGKILL after a later checkpoint resumes to the same run, decisions included."""
    reference = start(HOLDOUT_RETIRING, tmp_path, "reference")
    killed = start(HOLDOUT_RETIRING, tmp_path, "killed", stop_at=5000)
    wait_until_frozen(killed)
    state, _ = checkpoints.load_checkpoint(str(tmp_path / "killed" / checkpoints.CHECKPOINT_NAME))
    assert state["selector"]["retired"].tolist() == [True, False, False]
    assert len(state["sharing"]["comparison"]["decisions"]) >= 2
    kill_resume_and_compare(HOLDOUT_RETIRING, tmp_path, killed, reference)
    summary = json.loads((tmp_path / "killed" / "summary.json").read_text())
    same = json.loads((tmp_path / "reference" / "summary.json").read_text())
    assert summary["rule_choice"]["decisions"] == same["rule_choice"]["decisions"]
    assert [r["agent"] for r in summary["retired"]] == [0] and "held-out comparison" in summary["retired"][0]["reason"]
    assert summary["agent_updates"][0] == 0 and sum(summary["agent_updates"]) == 12000 // ROLLOUT
    assert all(d["estimate"][0] is None for d in summary["rule_choice"]["decisions"][1:])


@pytest.mark.parametrize("flags, words", [
    (["--selector", "holdout", "--no-shared-policy"], "drop it"),
    (["--holdout-share", "0.5"], "add --selector holdout"),
    (["--selector", "holdout", "--holdout-share", "1"], "in (0, 1)"),
    (["--selector", "holdout", "--holdout-max-kl", "0"], "must be positive"),
    (["--selector", "holdout", "--num-steps", "16"], "at least 32"),
    (["--selector", "holdout", "--holdout-window", "0"], "at least 1"),
    (["--holdout-refit"], "add --selector holdout"),
])
def test_what_holdout_cannot_serve_is_refused_in_one_line(tmp_path, flags, words):
    with pytest.raises(ConfigurationError) as refusal:
        ppo.train(["--runs-dir", str(tmp_path), "--no-progress", *flags])
    assert words in str(refusal.value) and "\n" not in str(refusal.value)
    assert not any(tmp_path.iterdir())  # nothing written


def test_dqn_refuses_holdout(tmp_path):
    with pytest.raises(ConfigurationError) as refusal:
        dqn.train(["--env-id", "MinAtar/Breakout-v1", "--runs-dir", str(tmp_path), "--selector", "holdout"])
    assert "independent learners" in str(refusal.value)


def test_the_selector_plays_the_last_rule_chosen_and_recommends_the_most_applied():
    selector = make_selector("holdout", 3)
    assert isinstance(selector, HeldOutChoice) and selector.sample() == 0  # before any decision
    for i in (2, 2, 1, 1, 1, 0):
        selector.choose(i)
    assert selector.sample() == 0
    assert selector.recommend() == 1  # the last half: 1, 1, 0
    selector.retire(0)
    assert selector.sample() == 1  # the last choice retired: the first live rule
    state = selector.state_dict()
    again = make_selector("holdout", 3)
    again.load_state_dict(state)
    assert again.choices == selector.choices and again.sample() == selector.sample()
    with pytest.raises(ValueError):
        selector.choose(3)


def test_a_window_chooses_on_the_mean_of_recent_estimates_and_refit_learns_from_every_step(tmp_path):
    summary = run(tmp_path, "run", "--total-timesteps", "6000", "--holdout-window", "3", "--holdout-refit")
    choice = summary["rule_choice"]
    assert choice["window"] == 3 and choice["refit"] is True
    decisions = choice["decisions"]
    for k, decision in enumerate(decisions):
        recent = decisions[max(0, k - 2):k + 1]
        mean = [np.mean([d["estimate"][i] for d in recent]) for i in range(3)]
        within = [i for i in range(3) if decision["kl"][i] <= choice["max_kl"]]
        expected = max(within, key=lambda i: (mean[i], -i)) if within else int(np.argmin(decision["kl"]))
        assert decision["chosen"] == expected
    # the chosen rule's update is made again from the whole rollout: no step is lost to the comparison
    assert summary["agent_learned_steps"] == [len(decisions) * ROLLOUT] * 3


def test_refit_applies_the_same_rules_as_without_it_on_the_first_update(tmp_path):
    plain = run(tmp_path, "plain", "--total-timesteps", "600")
    refit = run(tmp_path, "refit", "--total-timesteps", "600", "--holdout-refit")
    first, again = plain["rule_choice"]["decisions"][0], refit["rule_choice"]["decisions"][0]
    assert first == again  # the comparison is made before the refit
    assert plain["agent_learned_steps"][0] == 2 * (ROLLOUT - HELD) and refit["agent_learned_steps"][0] == 2 * ROLLOUT


def test_a_rule_whose_refit_diverges_is_retired_and_the_next_best_is_refitted(tmp_path, monkeypatch):
    """The first refit is made at an infinite step size, so it diverges: that rule is retired, the
    next best rule's update is refitted and applied instead, and no step of the rollout is lost."""
    import ppo_shared_policy

    original, diverged = ppo_shared_policy.HeldOutComparison._try, []

    def diverging_first_refit(self, policy, rule, next_obs, gae, train, held, *rest):
        if len(held) == 0 and not diverged:
            diverged.append(rule.index)
            rule._rate = math.inf
        return original(self, policy, rule, next_obs, gae, train, held, *rest)

    monkeypatch.setattr(ppo_shared_policy.HeldOutComparison, "_try", diverging_first_refit)
    # rules of fixed step size, so that whichever is refitted first keeps the rate set here (an
    # annealed rule's rate is recomputed from its schedule at each update)
    summary = run(tmp_path, "run", "--total-timesteps", "3000", "--holdout-refit",
                  "--agents", "learning_rate=0.0003", "learning_rate=0.001", "learning_rate=0.0001")
    (failed,) = diverged
    assert [r["agent"] for r in summary["retired"]] == [failed] and "held-out comparison" in summary["retired"][0]["reason"]
    decisions = summary["rule_choice"]["decisions"]
    assert decisions[0]["estimate"][failed] is not None  # it was scored, and chosen, before its refit diverged
    assert all(d["chosen"] != failed for d in decisions) and summary["agent_updates"][failed] == 0
    assert summary["agent_learned_steps"] == [len(decisions) * ROLLOUT] * 3


def test_the_torch_learner_makes_the_same_comparison(tmp_path):
    """--no-numpy-update (the learner CUDA uses): the same decisions as the numpy twin, to float error."""
    numpy_run = run(tmp_path, "numpy", "--total-timesteps", "1000")
    torch_run = run(tmp_path, "torch", "--total-timesteps", "1000", "--no-numpy-update")
    a, b = numpy_run["rule_choice"]["decisions"], torch_run["rule_choice"]["decisions"]
    assert len(a) == len(b) == 1000 // ROLLOUT
    assert a[0]["chosen"] == b[0]["chosen"]
    assert a[0]["estimate"] == pytest.approx(b[0]["estimate"], rel=1e-3, abs=1e-6)
    assert a[0]["kl"] == pytest.approx(b[0]["kl"], rel=1e-3, abs=1e-7)


def test_the_benchmark_runs_holdout_apart_and_scores_it_beside_the_default_command(tmp_path):
    import shared_policy_benchmark as bench

    args = bench.Args(setup="holdout", runs=True, envs=["Pusher-v5"], seeds=[1], total_timesteps=3000,
                      runs_dir=str(tmp_path / "runs"), traces_dir=str(tmp_path / "traces"), out=str(tmp_path / "out.json"))
    bench.main(args)
    figures, rounds = bench.grid.read_run_trace(bench.trace_file(args, "Pusher-v5", 1))
    assert figures["flags"] == bench.SETUPS["holdout"] and figures["rule_choice"]["updates"] == 3000 // 2048
    assert "decisions" not in figures["rule_choice"]  # the trace keeps how the decisions went, not each one
    result = json.loads((tmp_path / "out.json").read_text())
    (cell,) = result["cells"]
    assert result["measured"] == "holdout" and set(cell["raw"]) == {"holdout", "shared policy", *bench.ROWS}
    assert result["separated_share_mean"] == figures["rule_choice"]["separated_share"]
    assert set(result["paired"]) == {"shared policy", *bench.ROWS}
