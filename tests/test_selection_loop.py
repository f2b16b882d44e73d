"""selection_loop.py and run_logging.py against real TensorBoard event files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from torch.utils.tensorboard import SummaryWriter

from model_selectors import ReturnNormalizer
import ppo_mujoco_modsel as ppo
from run_logging import RoundLogger
from command_line import (ConfigurationError, SelectionArgs, build_selector, check_selection_args, estimate_horizon,
                          fail, selector_from_args)
from selection_loop import AgentFailure, run_experiment, run_selection


def test_round_logger_tags_and_summary(tmp_path):
    sel = build_selector("d3rb", 3, seed=0, horizon=100, fixed_agent=0)
    writer = SummaryWriter(str(tmp_path))
    log = RoundLogger(writer, sel, selector_name="d3rb", agent_labels=["a", "b", "c"], total_timesteps=1000,
                      progress=False)
    norm = ReturnNormalizer()
    steps = [0, 0, 0]
    rng = np.random.default_rng(0)
    for t in range(30):
        i = sel.sample()
        raw = float(rng.normal(-10 * i, 1.0))
        steps[i] += 10
        r = norm(raw, agent=i)
        sel.update(i, r)
        log.log_round(sum(steps), i, raw, 10, r)
    log.tick(sum(steps), every_s=0.0)
    summary = log.write_summary(str(tmp_path), {"seed": 0}, steps)
    writer.close()

    acc = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    expected = {"charts/episodic_return", "charts/episodic_length", "charts/SPS", "selector/agent",
                "selector/normalized_return"}
    expected |= {f"selector/fraction/{i}" for i in range(3)}
    expected |= {f"selector/{k}/{i}" for k in ("count", "mean_reward", "d_hat", "potential") for i in range(3)}
    expected |= {f"agents/{i}/episodic_return" for i in range(3)}
    assert expected <= tags, expected - tags
    assert len(acc.Scalars("selector/agent")) == 30
    last = [acc.Scalars(f"selector/fraction/{i}")[-1].value for i in range(3)]
    assert sum(last) == pytest.approx(1.0, abs=1e-6)

    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    assert on_disk["rounds"] == 30 and on_disk["global_step"] == 300
    assert [a["rounds"] for a in on_disk["agents"]] == [len(acc.Scalars(f"agents/{i}/episodic_return")) for i in range(3)]
    assert sum(a["fraction"] for a in on_disk["agents"]) == pytest.approx(1.0)
    assert "seconds" not in on_disk["agents"][0]  # only when the script measured it


def test_summary_per_agent_seconds_give_per_agent_sps(tmp_path):
    sel = build_selector("round_robin", 3, seed=0, horizon=10, fixed_agent=0)
    writer = SummaryWriter(str(tmp_path))
    log = RoundLogger(writer, sel, selector_name="round_robin", agent_labels=["a", "b", "c"], total_timesteps=10,
                      progress=False)
    summary = log.write_summary(str(tmp_path), {}, [100, 50, 0], agent_seconds=[2.0, 0.5, 0.0])
    writer.close()
    agents = json.loads((tmp_path / "summary.json").read_text())["agents"]
    assert [a["seconds"] for a in agents] == [2.0, 0.5, 0.0]
    assert [a["sps"] for a in agents] == [50.0, 100.0, None]  # an agent never played has no SPS
    assert summary["agents"][1]["sps"] == 100.0


def test_build_selector_passes_only_accepted_flags():
    flags = dict(seed=1, c=2.0, delta=0.05, d_min=0.5, horizon=50, fixed_agent=2)
    assert build_selector("fixed", 3, **flags).sample() == 2
    assert build_selector("corral", 3, **flags).horizon == 50
    assert build_selector("d3rb", 3, **flags).d_min == 0.5
    with pytest.raises(ValueError, match="valid choices"):
        build_selector("bogus", 3, **flags)
    # a constant left as None keeps each selector's own default: the paper's for d3rb
    unset = dict(seed=1, horizon=50, c=None, delta=None, d_min=None, window=None, warmup=None, commit=None)
    paper, budget = build_selector("d3rb", 3, **unset), build_selector("d3rb_budget", 3, **unset)
    assert (paper.c, paper.delta, paper.d_min) == (1.0, 0.01, 1.0)
    assert (budget.c, budget.window, budget.warmup, budget.commit) == (0.25, 20, 0.1, 0.2)
    with pytest.raises(ValueError, match=r"\[0, 2\]"):
        build_selector("fixed", 3, **{**flags, "fixed_agent": 3})


def test_estimate_horizon():
    assert estimate_horizon(1_000_000, 1000) == 1000
    assert estimate_horizon(1500, 1000) == 2
    assert estimate_horizon(10, None) == 2


def test_the_library_raises_a_typed_error_and_an_entry_point_prints_one_line_and_exits_2(tmp_path):
    with pytest.raises(ConfigurationError) as raised:
        fail("bad thing\nsecond line")
    assert str(raised.value) == "bad thing second line" and isinstance(raised.value, ValueError)
    code = "from command_line import exit_on_error, fail\nwith exit_on_error(): fail('bad thing\\nsecond line')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=str(tmp_path), env={"PYTHONPATH": str(Path(__file__).parents[1])})
    assert proc.returncode == 2
    assert proc.stderr == "error: bad thing second line\n"


def test_a_bad_configuration_raises_before_anything_is_written_and_a_caller_can_catch_it(tmp_path):
    args = SelectionArgs(eval_episodes=3, runs_dir=str(tmp_path))
    with pytest.raises(ConfigurationError, match="--eval-episodes: my_script cannot play a saved agent"):
        run_experiment(args, [("a", {}, args)], None, None, None, "my_script")  # no saved_policy
    assert list(tmp_path.iterdir()) == []  # no run folder was made
    with pytest.raises(ConfigurationError, match="unknown selector 'nope'; choose one of: d3rb"):
        check_selection_args(ppo.Args(selector="nope"), 2)


def test_run_rounds_nan_return_retires_the_agent_and_goes_on(tmp_path, capsys):
    """Algorithm 2's loop: a NaN return retires its agent (one warning line; not reported to the
    selector; its steps still count) and the others play out the budget."""
    sel = build_selector("round_robin", 2, seed=0, horizon=10, fixed_agent=0)
    writer = SummaryWriter(str(tmp_path))
    log = RoundLogger(writer, sel, selector_name="round_robin", agent_labels=["a", "b"], total_timesteps=100,
                      progress=False)
    returns = iter([1.0, 2.0, 3.0, float("nan")] + [5.0] * 20)
    played = []

    def play(i, step, left):
        played.append(i)
        return True, next(returns), 10, 10

    global_step, _ = run_selection(sel, ReturnNormalizer(), log, 100, play)
    writer.close()
    assert global_step == 100 and played == [0, 1, 0, 1] + [0] * 6
    assert sel.retired.tolist() == [False, True] and sel.counts.tolist() == [8, 1]
    (warning,) = capsys.readouterr().err.strip().splitlines()
    assert warning.startswith("warning: agent 1 (b) failed at step 40") and "non-finite episodic return" in warning
    assert log.retired == [{"agent": 1, "label": "b", "step": 40, "reason": "non-finite episodic return (nan)"}]
    acc = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    acc.Reload()
    assert [e.value for e in acc.Scalars("charts/episodic_return")] == [1.0, 2.0, 3.0] + [5.0] * 6
    assert [(e.step, e.value) for e in acc.Scalars("selector/retired/1")] == [(40, 1.0)]


def test_run_rounds_budget_and_per_agent_seconds(tmp_path):
    sel = build_selector("round_robin", 2, seed=0, horizon=10, fixed_agent=0)
    writer = SummaryWriter(str(tmp_path))
    log = RoundLogger(writer, sel, selector_name="round_robin", agent_labels=["a", "b"], total_timesteps=25,
                      progress=False)
    calls = []

    def play(i, step, left):  # 10-step episodes; the one cut short by the budget is not finished
        calls.append((i, step, left))
        taken = min(10, left)
        return taken == 10, float(i), taken, taken

    global_step, seconds = run_selection(sel, ReturnNormalizer(), log, 25, play)
    writer.close()
    assert global_step == 25
    assert calls == [(0, 0, 25), (1, 10, 15), (0, 20, 5)]
    assert log.rounds == 2 and sel.counts.tolist() == [1, 1]  # the cut-short episode is not reported
    assert len(seconds) == 2 and all(s > 0 for s in seconds)
    acc = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    acc.Reload()
    assert acc.Scalars("charts/SPS")[-1].step == 25


def test_an_agent_that_fails_on_shared_data_is_retired_before_the_checkpoint_of_that_round(tmp_path, capsys):
    """Agent 0 fails in round 3 and, in the same round, agent 2 fails on agent 0's shared data: the
    checkpoint written at the end of that round already has both retired, so a run stopped right
    after it and resumed never plays agent 2 again."""
    sel = build_selector("round_robin", 3, seed=0, horizon=10, fixed_agent=0)
    writer = SummaryWriter(str(tmp_path))
    log = RoundLogger(writer, sel, selector_name="round_robin", agent_labels=["a", "b", "c"], total_timesteps=200,
                      progress=False)
    pending, checkpoints_written = [], []

    def play(i, step, left):
        if step == 30:  # round 4: agent 0 fails; agent 2 failed while learning from agent 0's data
            pending.append((2, "non-finite loss on agent 0's rollout"))
            failure = AgentFailure("floating-point error in update 3")
            failure.steps_taken = 4
            raise failure
        return True, 1.0, 10, 10

    def side_failures():
        found = list(pending)
        pending.clear()
        return found

    def after_round(step, seconds):
        checkpoints_written.append((step, sel.state_dict()))
        if step == 34:
            raise StopIteration  # the run is stopped right after this checkpoint

    with pytest.raises(StopIteration):
        run_selection(sel, ReturnNormalizer(), log, 200, play, after_round=after_round, side_failures=side_failures)
    step, state = checkpoints_written[-1]
    assert step == 34 and state["retired"].tolist() == [True, False, True]
    resumed = build_selector("round_robin", 3, seed=0, horizon=10, fixed_agent=0)
    resumed.load_state_dict(state)
    played = []

    def play_on(i, step, left):
        played.append(i)
        return True, 1.0, 10, 10

    run_selection(resumed, ReturnNormalizer(), log, 200, play_on, start_step=34, side_failures=side_failures)
    writer.close()
    assert played and set(played) == {1}
    assert [r["agent"] for r in log.retired] == [0, 2]


@pytest.mark.parametrize("flags, message", [
    ({"selector": "ucb", "selector_window": 5}, "--selector ucb does not take --selector-window; it takes --selector-delta"),
    ({"selector": "round_robin", "selector_early_stop": True},
     "--selector round_robin does not take --selector-early-stop; it takes no selector flag"),
    ({"selector": "d3rb", "fixed_agent": 1}, "--selector d3rb does not take --fixed-agent; it takes --selector-c, "
                                              "--selector-d-min, --selector-delta"),
])
def test_a_selector_flag_the_selector_does_not_take_is_refused_naming_those_it_takes(flags, message):
    with pytest.raises(ConfigurationError) as refused:
        check_selection_args(ppo.Args(**flags), 3)
    assert str(refused.value) == message
    check_selection_args(ppo.Args(selector="trend_halving", selector_window=5, selector_early_stop=True), 3)


def test_a_bad_selector_value_names_its_flag():
    with pytest.raises(ConfigurationError, match=r"^--selector-window must be an integer >= 2"):
        selector_from_args(ppo.Args(selector="trend_halving", selector_window=1), 3, 1000)
    with pytest.raises(ConfigurationError, match=r"^--selector-eta must be an integer >= 2"):
        selector_from_args(ppo.Args(selector="successive_halving", selector_eta=1), 3, 1000)
