"""Unit tests of model_selectors.py, on synthetic learners (no RL)."""

import math
import pickle

import numpy as np
import pytest

from model_selectors import SELECTORS, ReturnNormalizer, make_selector, observe_return, selector_param_names

ROUNDS = 2000


def build(name, num_agents=4, seed=0, **params):
    if name == "corral":
        params.setdefault("horizon", ROUNDS)
    if name == "fixed":
        params.setdefault("agent", num_agents - 1)
    return make_selector(name, num_agents, seed=seed, **params)


def play(selector, rewards):
    """Play `selector` against a fixed stream of uniform rewards; return its choices."""
    choices = []
    for r in rewards:
        i = selector.sample()
        choices.append(i)
        selector.update(i, float(r))
    return choices


@pytest.fixture(scope="module")
def reward_stream():
    return np.random.default_rng(123).random(ROUNDS)


# --- every selector ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SELECTORS))
def test_choices_in_range_and_stats_shapes(name, reward_stream):
    sel = build(name)
    choices = play(sel, reward_stream)
    assert all(isinstance(c, int) and 0 <= c < 4 for c in choices)
    assert sel.counts.sum() == ROUNDS
    np.testing.assert_array_equal(sel.counts, np.bincount(choices, minlength=4))
    stats = sel.stats()
    assert {"count", "mean_reward"} <= set(stats)
    for key, value in stats.items():
        assert np.shape(value) in ((4,), ()), key
    np.testing.assert_allclose(stats["mean_reward"] * stats["count"], sel.reward_sums)


@pytest.mark.parametrize("name", list(SELECTORS))
def test_same_seed_same_choices(name, reward_stream):
    assert play(build(name, seed=7), reward_stream) == play(build(name, seed=7), reward_stream)


@pytest.mark.parametrize("name", ["d3rb", "ed2rb", "corral", "exp3", "ucb"])
def test_different_seeds_break_ties_differently(name, reward_stream):
    runs = {tuple(play(build(name, seed=s), reward_stream[:200])) for s in range(5)}
    assert len(runs) > 1


@pytest.mark.parametrize("name", list(SELECTORS))
def test_state_dict_resume_continues_identically(name, reward_stream):
    half = ROUNDS // 2
    reference = build(name, seed=3)
    first = play(reference, reward_stream[:half])
    state = reference.state_dict()
    # Plain numpy/python only, so it survives pickling into a checkpoint.
    restored_state = pickle.loads(pickle.dumps(state))
    rest_reference = play(reference, reward_stream[half:])

    fresh = build(name, seed=999)  # a different seed: the RNG must come from the state
    fresh.load_state_dict(restored_state)
    assert play(fresh, reward_stream[half:]) == rest_reference
    assert len(first) == half


@pytest.mark.parametrize("name", list(SELECTORS))
def test_bad_updates_raise(name):
    sel = build(name)
    for agent in (-1, 4, 1.5, "0", True):
        with pytest.raises(ValueError, match="agent"):
            sel.update(agent, 0.5)
    for reward in (math.nan, math.inf, -math.inf, -0.01, 1.01, "0.5", None):
        with pytest.raises(ValueError, match="reward"):
            sel.update(0, reward)
    assert sel.counts.sum() == 0, "a rejected update must not change the state"


def test_bad_construction_raises_with_choices():
    with pytest.raises(ValueError, match="d3rb.*ed2rb.*classic.*corral.*exp3.*ucb.*successive_halving.*round_robin"):
        make_selector("thompson", 3)
    with pytest.raises(ValueError, match="valid: c, d_min, delta"):
        make_selector("d3rb", 3, horizon=10)
    for m in (0, -2, 2.5, True):
        with pytest.raises(ValueError, match="num_agents"):
            make_selector("d3rb", m)
    for name in ("d3rb", "ed2rb", "classic", "ucb"):
        for delta in (0.0, 1.0, 1.5, -0.1):
            with pytest.raises(ValueError, match="delta"):
                make_selector(name, 3, delta=delta)
    for name in ("d3rb", "ed2rb"):
        with pytest.raises(ValueError, match="d_min"):
            make_selector(name, 3, d_min=0.0)
        with pytest.raises(ValueError, match="c must"):
            make_selector(name, 3, c=-1.0)
    for agent in (-1, 3):
        with pytest.raises(ValueError, match=r"fixed agent must be an integer in \[0, 2\]"):
            make_selector("fixed", 3, agent=agent)
    with pytest.raises(ValueError, match="horizon"):
        make_selector("corral", 3, horizon=1)
    for eta in (1, 2.5):
        with pytest.raises(ValueError, match="eta"):
            make_selector("successive_halving", 3, eta=eta)
    for window in (0, 2.5):
        with pytest.raises(ValueError, match="window"):
            make_selector("d3rb_budget", 3, window=window)
    for key in ("warmup", "commit"):
        for value in (-0.1, 1.0, True):
            with pytest.raises(ValueError, match=key):
                make_selector("d3rb_budget", 3, **{key: value})
    with pytest.raises(ValueError, match="multipliers"):
        make_selector("classic", 3, multipliers=[1.0, 2.0])
    with pytest.raises(ValueError, match="unknown parameter"):
        make_selector("round_robin", 3, delta=0.1)
    assert selector_param_names("fixed") == {"agent"}


def test_fixed_and_round_robin(reward_stream):
    assert set(play(build("fixed", agent=2), reward_stream)) == {2}
    assert play(build("round_robin"), reward_stream[:8]) == [0, 1, 2, 3, 0, 1, 2, 3]


# --- D3RB -------------------------------------------------------------------------------------


def hand_built_d3rb(d_hat_of_loser):
    """Agent 0: 100 rewards of 1; agent 1: 99 rewards of 0 and a chosen d̂, about to play once more."""
    sel = make_selector("d3rb", 2)
    for _ in range(100):
        sel.update(0, 1.0)
    for _ in range(99):
        sel.update(1, 0.0)
    sel.d_hat[1] = d_hat_of_loser
    return sel


def test_d3rb_misspecification_test_doubles_when_it_must():
    # After the next update agent 1 has n = 100 and mean 0, agent 0 mean 1, and
    # w(100) = sqrt(ln(2 ln 100 / 0.01) / 100) ≈ 0.261: the test 0 + 0.261 + d̂/10 <= 1 − 0.261
    # holds exactly while d̂ <= 4.77.
    width = math.sqrt(math.log(2 * math.log(100) / 0.01) / 100)
    assert 0.0 + width + 4.7 / 10 <= 1.0 - width < 0.0 + width + 4.8 / 10
    sel = hand_built_d3rb(4.7)
    sel.update(1, 0.0)
    assert sel.d_hat[1] == 9.4
    assert sel.potentials[1] == pytest.approx(94.0)
    assert sel.d_hat[0] == 1.0

    sel = hand_built_d3rb(4.8)
    sel.update(1, 0.0)
    assert sel.d_hat[1] == 4.8, "just above the threshold the test must not trigger"
    assert sel.potentials[1] == pytest.approx(48.0)


def test_d3rb_misspecification_test_leaves_equal_agents_alone():
    sel = make_selector("d3rb", 3)
    for _ in range(300):
        for i in range(3):
            sel.update(i, 0.5)
    np.testing.assert_array_equal(sel.d_hat, np.ones(3))
    np.testing.assert_allclose(sel.potentials, np.sqrt(300))


def plateau_learner(level):
    return lambda n: level


def climbing_learner(n):
    # 0 at first, 0.45 at its 60th play, ~0.9 by its 100th.
    return 0.9 / (1.0 + math.exp(-(n - 60) / 10))


def run_learners(name, curves, rounds, seed, check=None):
    """Selector against learners whose expected reward is curve(own play count); Bernoulli rewards."""
    rng = np.random.default_rng(10_000 + seed)
    sel = make_selector(name, len(curves), seed=seed, **({"horizon": rounds} if name == "corral" else {}))
    plays = np.zeros(len(curves), dtype=int)
    choices = []
    for t in range(rounds):
        i = sel.sample()
        plays[i] += 1
        sel.update(i, float(rng.random() < curves[i](plays[i])))
        choices.append(i)
        if check is not None:
            check(sel, t)
    return sel, np.array(choices)


def test_d3rb_potential_identity_and_balancing_lemma():
    curves = [plateau_learner(0.9), plateau_learner(0.6), plateau_learner(0.3)]
    worst_ratio = []

    def check(sel, t):
        np.testing.assert_allclose(sel.potentials, sel.d_hat * np.sqrt(sel.counts))
        if sel.counts.min() > 0:
            ratio = sel.potentials.max() / sel.potentials.min()
            worst_ratio.append(ratio)
            assert ratio <= 3.0, f"round {t}: max φ / min φ = {ratio:.3f}"
            # Resource allocation theorem: n_i/t within a factor 9 of (1/d̂_i)^2 / Σ_j (1/d̂_j)^2.
            target = sel.d_hat ** -2.0 / np.sum(sel.d_hat ** -2.0)
            fractions = sel.counts / sel.counts.sum()
            assert np.all(fractions <= 9 * target) and np.all(fractions >= target / 9)

    for seed in range(3):
        sel, _ = run_learners("d3rb", curves, 3000, seed, check)
        assert sel.d_hat.max() > 1.0, "the poor learners must have been flagged at least once"
    assert max(worst_ratio) > 1.0


def test_d3rb_gives_most_rounds_to_the_best_plateau():
    curves = [plateau_learner(0.9), plateau_learner(0.6), plateau_learner(0.3)]
    for seed in range(3):
        sel, _ = run_learners("d3rb", curves, 3000, seed)
        assert np.argmax(sel.counts) == 0
        assert sel.counts[0] > 0.5 * sel.counts.sum()
        assert sel.counts[1] > sel.counts[2]


def test_nonstationarity_d3rb_adapts_ucb_overcommits():
    """The paper's argument against bandits: an early leader (0.6) against a late climber."""
    curves = [plateau_learner(0.6), climbing_learner]
    d3rb_share, ucb_share = [], []
    for seed in range(5):
        rounds = 3000
        _, choices = run_learners("d3rb", curves, rounds, seed)
        d3rb_share.append(choices[-rounds // 4:].mean())
        _, choices = run_learners("ucb", curves, rounds, seed)
        ucb_share.append(choices[-rounds // 4:].mean())
    assert min(d3rb_share) > 0.8, d3rb_share
    assert max(ucb_share) < 0.2, ucb_share


# --- Corral and EXP3 --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["corral", "exp3"])
def test_distribution_stays_on_simplex(name, reward_stream):
    sel = build(name, num_agents=5)
    for r in reward_stream:
        i = sel.sample()
        sel.update(i, float(r) ** 3)
        probs = sel.stats()["prob"]
        assert np.all(probs >= 0) and probs.sum() == pytest.approx(1.0, abs=1e-9)
        if name == "corral":
            assert probs.min() >= sel.gamma / 5 - 1e-15


def test_corral_learns_the_better_agent():
    sel, _ = run_learners("corral", [plateau_learner(0.2), plateau_learner(0.9)], 3000, seed=0)
    assert sel.mixed_probs[1] > 0.5
    assert np.all(sel.etas >= 1 / math.sqrt(3000) - 1e-15)


# --- ReturnNormalizer -------------------------------------------------------------------------


def test_normalizer_fixed_range_is_affine_and_clipped():
    norm = ReturnNormalizer(-100.0, 100.0)
    assert norm(0.0, agent=0) == 0.5
    assert norm(50.0, agent=0) == 0.75
    assert norm(-300.0, agent=1) == 0.0
    assert norm(1e6, agent=1) == 1.0


def test_normalizer_adaptive_range_negative_returns_and_degenerate():
    norm = ReturnNormalizer()
    assert norm(-50.0, agent=0) == 0.5  # one value: degenerate range, no division by zero
    assert norm(-50.0, agent=1) == 0.5
    assert norm(-150.0, agent=2) == 0.0
    assert norm(-100.0, agent=0) == 0.5
    assert norm(-20.0, agent=0) == 1.0
    assert norm(-85.0, agent=0) == pytest.approx(0.5)
    assert (norm.low, norm.high) == (-150.0, -20.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_normalizer_rejects_non_finite_with_agent_index(bad):
    norm = ReturnNormalizer()
    norm(1.0, agent=0)
    with pytest.raises(ValueError, match="agent 3"):
        norm(bad, agent=3)
    assert (norm.low, norm.high) == (1.0, 1.0), "a rejected return must not move the range"


def test_normalizer_bad_range():
    for low, high in ((1.0, 1.0), (2.0, 1.0), (0.0, math.nan)):
        with pytest.raises(ValueError, match="low < high"):
            ReturnNormalizer(low, high)
    with pytest.raises(ValueError, match="both"):
        ReturnNormalizer(0.0, None)


def test_normalizer_unknown_mode_names_the_choices():
    with pytest.raises(ValueError, match="minmax, quantile, arrival"):
        ReturnNormalizer(mode="zscore")


def _learning_returns(rounds=600, num_agents=4, seed=5):
    """Raw returns that drift upwards at agent-specific speeds, so the adaptive range keeps moving."""
    rng = np.random.default_rng(seed)
    return rng, lambda i, n: 100.0 * (i + 1) * math.log1p(n) + 30.0 * rng.standard_normal()


@pytest.mark.parametrize("mode", ["minmax", "quantile"])
@pytest.mark.parametrize("name", ["d3rb", "d3rb_budget", "ed2rb", "classic", "ucb", "exp3",
                                  "successive_halving", "round_robin"])
def test_one_scale_statistics_equal_those_recomputed_with_the_final_range(name, mode):
    sel = build(name, horizon=600) if name == "successive_halving" else build(name)
    norm = ReturnNormalizer(mode=mode)
    rng, curve = _learning_returns()
    raw = [[] for _ in range(4)]
    for t in range(600):
        sel.set_progress(t / 600)
        i = sel.sample()
        value = curve(i, len(raw[i]))
        raw[i].append(value)
        observe_return(sel, norm, i, value)
    every = np.concatenate([np.asarray(r) for r in raw])
    if mode == "minmax":
        low, high = every.min(), every.max()
    else:
        low, high = np.quantile(every, [0.05, 0.95])
    assert (norm.low, norm.high) == (pytest.approx(low), pytest.approx(high))
    for i in range(4):
        expected = np.clip((np.asarray(raw[i]) - low) / (high - low), 0.0, 1.0)
        np.testing.assert_allclose(sel.history[i], expected, rtol=1e-12, atol=1e-12)
        assert sel.reward_sums[i] == pytest.approx(expected.sum(), rel=1e-12, abs=1e-9)
    if name == "exp3":
        recomputed = [sum((1 - r) / p for r, p in zip(h, ps)) for h, ps in zip(sel.history, sel.play_probs)]
        np.testing.assert_allclose(sel.loss_estimates, recomputed, rtol=1e-9)


def test_arrival_normalisation_keeps_each_reward_on_its_own_scale():
    """The paper's normalisation: an early mediocre return keeps the high reward it got then."""
    sel, norm = build("d3rb", num_agents=2), ReturnNormalizer(mode="arrival")
    for agent, value in [(0, 0.0), (1, 10.0), (0, 100.0), (1, 1000.0)]:
        observe_return(sel, norm, agent, value)
    assert sel.history[1] == [1.0, 1.0]  # 10 was the best yet when it arrived
    one_scale, norm2 = build("d3rb", num_agents=2), ReturnNormalizer(mode="minmax")
    for agent, value in [(0, 0.0), (1, 10.0), (0, 100.0), (1, 1000.0)]:
        observe_return(one_scale, norm2, agent, value)
    assert one_scale.history[1] == [0.01, 1.0]


def test_successive_halving_schedule_and_eliminations():
    sel = build("successive_halving", num_agents=5, horizon=1000, schedule="rounds")
    assert sel.rung_sizes == [5, 3, 2, 1]
    r0 = 1000 / (5 + 3 * 2 + 2 * 4 + 1 * 8)
    assert sel.rung_lengths == [math.floor(r0 * 2**k) for k in range(4)]
    quality = [0.1, 0.9, 0.5, 0.7, 0.3]  # agent 1 best, then 3, then 2
    choices = play(sel, [0.0] * 0)
    for _ in range(1000):
        i = sel.sample()
        choices.append(i)
        sel.update(i, quality[i])
    first = sel.rung_lengths[0]
    assert sorted(choices[: 5 * first]) == sorted(list(range(5)) * first)  # rung 0 in turn
    after_first = set(choices[5 * first: 5 * first + 3 * sel.rung_lengths[1]])
    assert after_first == {1, 2, 3}
    assert set(choices[-sel.rung_lengths[3]:]) == {1} and sel.recommend() == 1
    assert sum(n * length for n, length in zip(sel.rung_sizes, sel.rung_lengths)) <= 1000


def test_successive_halving_rungs_in_shares_of_the_step_budget():
    """With schedule="steps" a rung ends when the reported progress passes its share of the budget,
    however many episodes that took: here agent 0's episodes are ten times shorter."""
    sel = build("successive_halving", num_agents=4, eta=2)  # sizes 4, 2, 1: weights 4, 4, 4
    np.testing.assert_allclose(sel.rung_ends, [1 / 3, 2 / 3, 1.0])
    quality, length = [0.2, 0.9, 0.5, 0.7], [1, 10, 10, 10]
    step, budget, log = 0, 3000, []
    while step < budget:
        sel.set_progress(step / budget)
        i = sel.sample()
        log.append((step, i, sel.rung))
        sel.update(i, quality[i])
        step += length[i]
    first_rung_2 = next(s for s, _, rung in log if rung == 2)
    assert budget * 2 / 3 <= first_rung_2 < budget * 2 / 3 + 10
    assert {i for s, i, rung in log if rung == 1} == {1, 3}
    assert {i for s, i, rung in log if rung == 2} == {1} and sel.recommend() == 1
    with pytest.raises(ValueError, match="schedule"):
        make_selector("successive_halving", 3, schedule="episodes")


def test_successive_halving_ranks_by_the_rung_not_the_past():
    """An agent that was bad in rung 0 but is best in rung 1 must survive rung 1."""
    sel = build("successive_halving", num_agents=3, horizon=300, schedule="rounds")  # sizes 3, 2, 1
    played = [0, 0, 0]
    for _ in range(300):
        i = sel.sample()
        played[i] += 1
        in_rung_1 = sel.rung == 1
        reward = {0: 0.6, 1: 0.0 if not in_rung_1 else 1.0, 2: 0.5}[i] if i != 1 or in_rung_1 else 0.55
        sel.update(i, reward)
    assert sel.active.tolist() == [False, True, False]


def test_d3rb_budget_warm_up_balance_commit():
    """In turn and unjudged for the first 30% of the budget, D3RB after, the best recent agent
    alone in the last 20%."""
    sel = build("d3rb_budget", num_agents=3, warmup=0.3, commit=0.2, c=0.1)
    quality = [0.0, 1.0, 0.5]
    choices = []
    for t in range(300):
        sel.set_progress(t / 300)
        i = sel.sample()
        choices.append(i)
        sel.update(i, quality[i])
        if t == 89:
            assert np.bincount(choices).tolist() == [30, 30, 30]
            np.testing.assert_array_equal(sel.d_hat, [1.0, 1.0, 1.0])
    assert sel.d_hat[0] >= sel.d_hat[2] > 1.0 and sel.d_hat[1] == 1.0
    assert set(choices[240:]) == {1}
    assert np.bincount(choices[90:240], minlength=3)[1] > 100


def test_d3rb_budget_commits_once_to_the_best_recent_agent():
    """The commit phase keeps the agent that led when it started, through a later dip."""
    sel = build("d3rb_budget", num_agents=2, warmup=0.1, commit=0.5, window=5)
    choices = []
    for t in range(200):
        sel.set_progress(t / 200)
        i = sel.sample()
        choices.append(i)
        sel.update(i, {0: 0.9 if t < 150 else 0.0, 1: 0.5}[i])
    assert sel.committed == 0 and set(choices[100:]) == {0}
    assert sel.recommend() == 0  # the agent trained to the end, although its recent mean is now the lower


@pytest.mark.parametrize("name", ["trend_halving", "successive_halving", "classic", "d3rb_budget", "d3rb", "fixed"])
def test_dropped_agents_are_the_ones_sample_no_longer_returns(name):
    """`dropped`: set aside for good and never sampled again while a kept agent is there; it
    empties of an agent only if that one is sampled again, after every kept one has failed."""
    sel = build(name, num_agents=3, **({"c": 0.1} if name in ("classic", "d3rb_budget") else {}))
    quality = [0.2, 0.9, 0.5]
    first_dropped = {}
    for t in range(600):
        sel.set_progress(t / 600)
        i = sel.sample()
        assert not sel.dropped()[i] and sel.in_play()[i]
        for j in np.flatnonzero(sel.dropped()):
            first_dropped.setdefault(int(j), t)
        sel.update(i, quality[i])
    dropped = sel.dropped()
    assert not (dropped & sel.retired).any()
    if name in ("d3rb", "fixed"):  # neither sets an agent aside
        assert not dropped.any() and not first_dropped
        return
    assert dropped.tolist() == [True, False, True] and sel.recommend() == 1
    assert sel.in_play().tolist() == [False, True, False]
    sel.retire(1)  # the kept agent fails: a dropped one plays again, and is no longer dropped
    sel.set_progress(0.99)
    back = sel.sample()
    assert back in (0, 2) and not sel.dropped()[back] and not sel.dropped()[1]
    assert sel.in_play()[back] and not sel.in_play()[1]  # retired is not in play


def test_d3rb_budget_rejects_schedules_without_a_balancing_phase():
    with pytest.raises(ValueError, match="warmup \\+ commit"):
        make_selector("d3rb_budget", 3, warmup=0.5, commit=0.5)


def test_d3rb_budget_balancing_follows_a_change_that_the_cumulative_mean_hides():
    """Agent 0 is the best for 300 plays then collapses; d3rb_budget's window notices, the
    cumulative mean (the paper's D3RB) keeps favouring it far longer. With warmup = commit = 0
    d3rb_budget balances throughout, as without a budget."""
    def run(name):
        schedule = {"warmup": 0.0, "commit": 0.0} if name == "d3rb_budget" else {}
        sel = build(name, num_agents=2, c=0.25, **schedule)
        late = []
        for t in range(1200):
            i = sel.sample()
            r = (0.9 if sel.counts[0] < 300 else 0.1) if i == 0 else 0.5
            sel.update(i, r)
            if t >= 900:
                late.append(i)
        return np.mean(np.array(late) == 1)
    assert run("d3rb_budget") > 0.9
    assert run("d3rb_budget") > run("d3rb") + 0.2
