"""trend_halving (short-horizon bias) and recommendation_certainty, on synthetic learners."""

from __future__ import annotations

import numpy as np
import pytest

from model_selectors import make_selector, recommendation_certainty
from synthetic_learners import LearningCurveLearner, well_separated_suites


def play(selector, learners, horizon: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    for learner in learners:
        learner.reset(rng)
    choices = np.empty(horizon, dtype=np.int64)
    for t in range(horizon):
        selector.set_progress(t / horizon)
        i = selector.sample()
        selector.update(i, learners[i].play(rng))
        choices[t] = i
    return choices


def late_bloomer(delay: int):
    return [LearningCurveLearner(lo=0.02, hi=0.9, tau=80, delay=delay), LearningCurveLearner(lo=0.165, hi=0.55, tau=10)]


@pytest.mark.parametrize("delay", [200, 300, 500])
def test_trend_halving_keeps_a_late_bloomer_that_halving_drops(delay):
    shares = {}
    for name in ("trend_halving", "successive_halving"):
        shares[name] = np.mean([np.mean(play(make_selector(name, 2, seed=s, horizon=4000), late_bloomer(delay), 4000,
                                             s)[3000:] == 0) for s in range(3)])
    assert shares["trend_halving"] == 1.0
    if delay == 500:
        assert shares["successive_halving"] == 0.0  # ranked by its whole-rung mean, the climber loses


def test_trend_halving_ranks_a_flat_noisy_agent_by_its_mean():
    selector = make_selector("trend_halving", 2, seed=0, horizon=100)
    rng = np.random.default_rng(1)
    for _ in range(80):  # agent 0: flat around 0.5 with noise; agent 1: flat at 0.6
        selector.update(0, float(np.clip(0.5 + 0.2 * rng.standard_normal(), 0, 1)))
        selector.update(1, 0.6)
    m, slope, se = selector.trend(0)
    assert abs(m - 0.5) < 0.1 and abs(slope) < 3 * se  # no significant trend
    assert selector.forecast(0) == pytest.approx(m)  # so no extrapolation
    climbing = make_selector("trend_halving", 1, seed=0, horizon=100)
    for k in range(80):
        climbing.update(0, 0.1 + 0.005 * k)
    assert climbing.trend(0)[1] == pytest.approx(0.005)
    assert climbing.forecast(0) > climbing.trend(0)[0] + 0.005 * 2 * 0.9  # extrapolated over the next rung


def test_certainty_says_separated_only_when_the_agents_are_apart():
    apart = make_selector("round_robin", 2, seed=0)
    close = make_selector("round_robin", 2, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        apart.update(0, float(np.clip(0.8 + 0.05 * rng.standard_normal(), 0, 1)))
        apart.update(1, float(np.clip(0.3 + 0.05 * rng.standard_normal(), 0, 1)))
        close.update(0, float(np.clip(0.52 + 0.1 * rng.standard_normal(), 0, 1)))
        close.update(1, float(np.clip(0.50 + 0.1 * rng.standard_normal(), 0, 1)))
    sure = recommendation_certainty(apart)
    assert sure["recommended"] == 0 and sure["separated"] and sure["contenders"] == []
    unsure = recommendation_certainty(close)
    assert not unsure["separated"] and unsure["contenders"] == [1 - unsure["recommended"]]


def test_certainty_counts_a_rising_agent_as_a_contender():
    selector = make_selector("round_robin", 2, seed=0)
    for k in range(80):
        selector.update(0, 0.6)
        selector.update(1, min(1.0, 0.2 + 0.005 * k))  # at 0.6 by now, and climbing
    report = recommendation_certainty(selector)
    assert report["agents"]["1"]["improving"] and not report["agents"]["0"]["improving"]
    assert 1 in report["contenders"] or report["recommended"] == 1
    assert not report["separated"]


def climbing_and_dropped(dropped_level: float, dropped_plays: int = 40, dropped_noise: float = 0.02):
    """Agent 0 climbs from 0.3 to 0.8 over 400 plays; agent 1 was dropped after `dropped_plays`,
    flat at `dropped_level` (as a selector leaves a candidate it judged early)."""
    selector = make_selector("round_robin", 2, seed=0)
    rng = np.random.default_rng(3)
    for k in range(400):
        selector.update(0, float(np.clip(0.3 + 0.5 * k / 400 + 0.02 * rng.standard_normal(), 0, 1)))
    for _ in range(dropped_plays):
        selector.update(1, float(np.clip(dropped_level + dropped_noise * rng.standard_normal(), 0, 1)))
    return selector


def test_certainty_judges_a_dropped_agent_at_equal_plays_not_against_the_later_lead():
    # level with the recommendation when both had 40 plays: the lead came from more plays alone
    level = recommendation_certainty(climbing_and_dropped(0.35))
    assert level["recommended"] == 0 and not level["agents"]["1"]["improving"]
    assert level["agents"]["1"]["optimistic"] < level["agents"]["0"]["pessimistic"]  # the old rule ruled it out
    assert level["contenders"] == [1] and not level["separated"]
    at_equal = level["agents"]["1"]["recommended_pessimistic_at_equal_plays"]
    assert 0.25 < at_equal < 0.35  # agent 0's first 40 plays, not its last
    # behind the recommendation at equal plays as well, and flat: ruled out, but after 40 plays
    # of agent 0's 400 it is untested, and the run does not call that separated
    behind = recommendation_certainty(climbing_and_dropped(0.1))
    assert behind["contenders"] == [] and behind["untested"] == [1] and not behind["separated"]
    # ruled out after half the recommendation's plays or more: separated
    tested = recommendation_certainty(climbing_and_dropped(0.1, dropped_plays=200))
    assert tested["contenders"] == [] and tested["untested"] == [] and tested["separated"]


def test_certainty_measures_untested_by_steps_when_it_has_them():
    selector = climbing_and_dropped(0.1, dropped_plays=200)  # half of agent 0's plays ...
    by_plays = recommendation_certainty(selector)
    assert by_plays["separated"] and by_plays["untested"] == []
    # ... but a fifth of its steps (short episodes): left before it had comparable experience
    by_steps = recommendation_certainty(selector, agent_steps=[400_000, 80_000])
    assert by_steps["untested"] == [1] and not by_steps["separated"] and "steps" in by_steps["rule"]


def test_an_agent_that_never_played_is_untested_and_the_recommendation_not_separated():
    selector = make_selector("fixed", 3, seed=0, agent=1)
    for _ in range(100):
        selector.update(1, 0.9)
    report = recommendation_certainty(selector, agent_steps=[0, 100_000, 0])
    assert report["recommended"] == 1 and report["contenders"] == []
    assert report["untested"] == [0, 2] and report["never_played"] == [0, 2] and not report["separated"]
    selector.retire(2)  # a retired agent is out, not untested
    assert recommendation_certainty(selector)["untested"] == [0]


def test_certainty_keeps_an_agent_dropped_while_still_climbing():
    selector = make_selector("round_robin", 2, seed=0)
    for k in range(400):
        selector.update(0, 0.9)
    for k in range(60):
        selector.update(1, 0.05 + 0.004 * k)  # far below, but climbing when it was left
    report = recommendation_certainty(selector)
    assert report["agents"]["1"]["improving"] and report["agents"]["1"]["optimistic"] < report["agents"]["0"]["pessimistic"]
    assert report["contenders"] == [1] and report["contenders_improving"] == [1] and not report["separated"]


def test_verdict_line_names_contenders_and_untested_agents(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    from run_logging import RoundLogger

    # agent 0 leads after 400 plays; agent 1 was left after 40, level with agent 0 then (a
    # contender); agent 2 after 40, far behind then too (untested)
    selector = make_selector("round_robin", 3, seed=0)
    rng = np.random.default_rng(3)
    for k in range(400):
        selector.update(0, float(np.clip(0.3 + 0.5 * k / 400 + 0.02 * rng.standard_normal(), 0, 1)))
    for _ in range(40):
        selector.update(1, float(np.clip(0.35 + 0.02 * rng.standard_normal(), 0, 1)))
        selector.update(2, float(np.clip(0.05 + 0.02 * rng.standard_normal(), 0, 1)))
    writer = SummaryWriter(str(tmp_path))
    logger = RoundLogger(writer, selector, selector_name="round_robin", agent_labels=["a", "b", "c"],
                         total_timesteps=1000, progress=False)
    report = logger.certainty(agent_steps=[400_000, 40_000, 40_000])
    writer.close()
    assert report["contenders"] == [1] and report["untested"] == [2] and not report["separated"]
    assert report["verdict"].startswith("the recommendation is not separated from agent(s) 1 (b)")
    assert "untested (left with under half its experience): 2 (c)" in report["verdict"]


# trend_halving's two options: early_stop (a clearly beaten agent is not played to the rung's
# end) and incumbent (safe selection around one agent)


def regret(name: str, learners, horizon: int, seeds, **params) -> float:
    total = []
    for seed in seeds:
        kwargs = params if name == "d3rb" else {"horizon": horizon, **params}
        choices = play(make_selector(name, len(learners), seed=seed, **kwargs), learners, horizon, seed)
        best = max(learner.v_star for learner in learners)
        total.append(sum(best - learners[i].mean(n + 1) for i in range(len(learners))
                         for n in range(int(np.sum(choices == i)))))
    return float(np.mean(total))


@pytest.mark.parametrize("suite", list(well_separated_suites()))
def test_early_stop_brings_the_regret_on_well_separated_agents_below_d3rbs(suite):
    seeds = range(4)
    d3rb = regret("d3rb", well_separated_suites()[suite], 3000, seeds)
    early = regret("trend_halving", well_separated_suites()[suite], 3000, seeds, early_stop=True)
    plain = regret("trend_halving", well_separated_suites()[suite], 3000, seeds)
    assert early <= d3rb and early < plain


def test_early_stop_drops_a_beaten_agent_for_good_after_a_third_of_the_rung():
    learners = well_separated_suites()["3 plateaus 0.9/0.6/0.3"]
    selector = make_selector("trend_halving", 3, seed=0, horizon=3000, early_stop=True)
    choices = play(selector, learners, 3000, 0)
    # rung 0 is the first half of the budget: without early_stop each agent gets 500 of its rounds
    first_rung = choices[:1500]
    assert np.sum(first_rung == 2) < 300 and np.sum(first_rung == 1) < 400
    last_play = max(np.flatnonzero(choices == 2))
    assert last_play >= 1500 / 3 - 3  # not before the first third of the rung
    assert np.all(choices[last_play + 1:] != 2)


def test_early_stop_keeps_an_agent_that_is_still_climbing():
    # behind the plateau for the whole first rung, but rising: never dropped early
    learners = [LearningCurveLearner(lo=0.6, hi=0.6, tau=1), LearningCurveLearner(lo=0.0, hi=0.9, tau=300)]
    choices = play(make_selector("trend_halving", 2, seed=1, horizon=3000, early_stop=True), learners, 3000, 1)
    assert np.mean(choices[2250:] == 1) == 1.0


def test_the_incumbent_stays_unless_another_is_ahead_with_confidence():
    close = lambda: [LearningCurveLearner(lo=p, hi=p, tau=1, noise="gaussian", sigma=0.3) for p in (0.50, 0.55, 0.45)]
    for seed in range(3):
        kept = play(make_selector("trend_halving", 3, seed=seed, horizon=2000, incumbent=0), close(), 2000, seed)
        assert np.all(kept[1500:] == 0)  # within the noise: the incumbent keeps the run
    apart = [LearningCurveLearner(lo=p, hi=p, tau=1) for p in (0.2, 0.9, 0.5)]
    cut = play(make_selector("trend_halving", 3, seed=0, horizon=2000, incumbent=0, early_stop=True), apart, 2000, 0)
    # beaten with confidence at the cut, but never dropped early: it plays the whole first rung (half the budget)
    assert np.all(cut[1500:] == 1) and np.sum(cut == 0) > 400 and np.sum(cut == 2) < 200


def test_early_stop_and_incumbent_resume_exactly():
    learners = well_separated_suites()["5 plateaus 0.9 ... 0.1"]
    rng = np.random.default_rng(5)
    for learner in learners:
        learner.reset(rng)
    a = make_selector("trend_halving", 5, seed=5, horizon=2000, early_stop=True, incumbent=3)
    for t in range(700):
        a.set_progress(t / 2000)
        i = a.sample()
        a.update(i, learners[i].play(rng))
    b = make_selector("trend_halving", 5, seed=5, horizon=2000, early_stop=True, incumbent=3)
    b.load_state_dict(a.state_dict())
    assert not a.active.all()  # some agent was dropped early
    for t in range(700, 2000):
        a.set_progress(t / 2000)
        b.set_progress(t / 2000)
        i = a.sample()
        assert b.sample() == i
        reward = learners[i].play(rng)
        a.update(i, reward)
        b.update(i, reward)


@pytest.mark.parametrize("params, message", [({"incumbent": 3}, "incumbent must be an agent index in [0, 2]"),
                                             ({"early_stop": "yes"}, "early_stop must be true or false")])
def test_bad_options_are_refused_naming_the_valid_range(params, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        make_selector("trend_halving", 3, seed=0, **params)
