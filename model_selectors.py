"""Online model selectors for RL training (Afshar & Pacchiano, "Improved Training
Mechanism for Reinforcement Learning via Online Model Selection", arXiv 2512.02214).

Equation and algorithm numbers below are the paper's: Algorithm 1 is the D3RB selector,
Algorithm 2 the training loop (selection_loop.run_selection), eq. (10) the event E that sets
the confidence width, eq. (12) D3RB's misspecification test, eq. (26) (appendix) the test of
Classic balancing.

Every selector follows the interface of Algorithm 1:

    sel = make_selector("d3rb", num_agents=3, seed=0)
    i = sel.sample()          # which base agent plays the next episode
    sel.update(i, reward)     # its episodic return, normalised to [0, 1]
    sel.retire(i)             # agent i failed (diverged, crashed): never sample it again

`ReturnNormalizer` turns raw episodic returns into those [0, 1] rewards.

All state is plain numpy / python (see `state_dict`), so a selector can be
checkpointed and restored mid-run and continue the exact same sequence of choices.

Why the name: a top-level ``selectors.py`` would shadow the standard library's
``selectors`` module, which ``subprocess`` (and so torch and tensorboard) imports.
"""

from __future__ import annotations

import copy
import inspect
import math
from collections.abc import Sequence
from numbers import Integral, Real

import numpy as np

__all__ = [
    "Selector",
    "D3RB",
    "BudgetedD3RB",
    "ED2RB",
    "ClassicBalancing",
    "Corral",
    "EXP3",
    "UCB",
    "SuccessiveHalving",
    "TrendHalving",
    "RoundRobin",
    "Fixed",
    "HeldOutChoice",
    "SELECTORS",
    "make_selector",
    "selector_param_names",
    "ReturnNormalizer",
    "NORMALIZATIONS",
    "observe_return",
    "recommendation_certainty",
]


def _check_delta(delta: float) -> float:
    if not isinstance(delta, Real) or not 0.0 < float(delta) < 1.0:
        raise ValueError(f"delta must be in the open interval (0, 1), got {delta!r}")
    return float(delta)


def _check_positive(name: str, value: float) -> float:
    if not isinstance(value, Real) or not math.isfinite(float(value)) or float(value) <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _slope_and_error(values) -> tuple[float, float]:
    """Least-squares slope of `values` against their index, and its standard error; (0, 0) for
    fewer than 8 values, too few for a trend."""
    y = np.asarray(values, dtype=np.float64)
    n = len(y)
    if n < 8:
        return 0.0, 0.0
    x = np.arange(n, dtype=np.float64) - (n - 1) / 2.0
    sxx = float(x @ x)
    slope = float(x @ (y - y.mean())) / sxx
    residual = y - y.mean() - slope * x
    return slope, math.sqrt(float(residual @ residual) / (n - 2) / sxx)


def _confidence_width(counts: np.ndarray, num_agents: int, c: float, delta: float) -> np.ndarray:
    """c * sqrt(ln(M * max(1, ln n) / delta) / n), the width of event E (eq. (10) of arXiv 2512.02214).

    The paper prints the log-term as a nested fraction; this is the reading that makes
    event E, eq. (12) of arXiv 2512.02214 and the appendix derivation agree. ln n is 0 at n = 1 (and
    negative inside the log's argument would make no sense), so it is floored at 1.
    Entries with n = 0 get +inf: an agent never played has no estimate.
    """
    n = np.asarray(counts, dtype=np.float64)
    width = np.full(n.shape, np.inf)
    played = n > 0
    log_n = np.maximum(1.0, np.log(np.maximum(n[played], 1.0)))
    width[played] = c * np.sqrt(np.log(num_agents * log_n / delta) / n[played])
    return width


class Selector:
    """Common bookkeeping: counts n_i, reward sums u_i, input checks, seeded RNG, state.

    Subclasses implement `sample()` and `_after_update(agent, reward)`, and list the
    names of their array/scalar state in `_state_fields`.
    """

    name = "base"
    _state_fields: tuple[str, ...] = ()

    def __init__(self, num_agents: int, *, seed: int = 0):
        if isinstance(num_agents, bool) or not isinstance(num_agents, Integral) or num_agents < 1:
            raise ValueError(f"num_agents must be an integer >= 1, got {num_agents!r}")
        self.num_agents = int(num_agents)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.counts = np.zeros(self.num_agents, dtype=np.int64)
        self.reward_sums = np.zeros(self.num_agents, dtype=np.float64)
        self.means = np.zeros(self.num_agents, dtype=np.float64)  # u_i / n_i, 0 while unplayed
        self.rounds = 0  # Σ_i n_i, as a python int because the hot paths read it every round
        # every reward of every agent, in order, so that `resync` can put them on a new scale
        self.history: list[list[float]] = [[] for _ in range(self.num_agents)]
        self.retired = np.zeros(self.num_agents, dtype=bool)  # failed agents, never sampled again

    # -- interface -------------------------------------------------------------------
    def sample(self) -> int:
        raise NotImplementedError

    def update(self, agent: int, reward: float) -> None:
        """Record one finished episode of `agent` with normalised return `reward` in [0, 1]."""
        agent = self._check_agent(agent)
        if isinstance(reward, bool) or not isinstance(reward, Real):
            raise ValueError(f"reward must be a real number in [0, 1], got {reward!r} for agent {agent}")
        reward = float(reward)
        if not math.isfinite(reward) or not 0.0 <= reward <= 1.0:
            raise ValueError(
                f"reward must be finite and in [0, 1] (normalise returns first, e.g. with "
                f"ReturnNormalizer), got {reward!r} for agent {agent}"
            )
        self.counts[agent] += 1
        self.rounds += 1
        self.reward_sums[agent] += reward
        self.means[agent] = self.reward_sums[agent] / self.counts[agent]
        self.history[agent].append(reward)
        self._after_update(agent, reward)

    def retire(self, agent: int) -> None:
        """Agent `agent` has failed (a diverged network, a crashed env): it is never sampled or
        recommended again, and it no longer counts as a competitor in any test. Each selector
        redistributes over the rest in its own way (`_after_retire`). Retiring twice is a no-op."""
        agent = self._check_agent(agent)
        if self.retired[agent]:
            return
        self.retired[agent] = True
        self._after_retire(agent)

    def available(self) -> np.ndarray:
        """Mask of the agents `sample` may still return (empty: the run cannot go on)."""
        return ~self.retired

    def dropped(self) -> np.ndarray:
        """Mask of the agents this selector has set aside for good (eliminated by a test, cut at
        a rung, passed over by a commit): not retired, but `sample` returns them again only if
        every agent it kept fails. Agents that learn from each other's data train only those
        `in_play` (selection_loop.run_experiment's `is_live`)."""
        return np.zeros(self.num_agents, dtype=bool)

    def in_play(self) -> np.ndarray:
        """Mask of the agents neither retired nor dropped: those `sample` may return while any
        of them is left."""
        return ~self.retired & ~self.dropped()

    def resync(self, rewards) -> None:
        """Replace every reward seen so far by `rewards[i]` (agent i's rewards in play order, on
        the scale that holds now), keeping the choices already made and the selector's own
        decisions (d̂, eliminations, ...). `ReturnNormalizer` calls for it whenever its range
        moves, so that u_i/n_i is a mean on one scale."""
        rewards = [np.clip(np.asarray(r, dtype=np.float64), 0.0, 1.0) for r in rewards]
        if len(rewards) != self.num_agents or any(len(r) != n for r, n in zip(rewards, self.counts)):
            raise ValueError(f"resync needs each agent's {self.counts.tolist()} rewards, got "
                             f"{[len(r) for r in rewards]}")
        self.history = [r.tolist() for r in rewards]
        self.reward_sums = np.array([math.fsum(r) for r in self.history], dtype=np.float64)
        self.means = np.divide(self.reward_sums, self.counts, out=np.zeros(self.num_agents), where=self.counts > 0)
        self._rebuild_caches()
        self._after_resync()

    def stats(self) -> dict:
        """Per-agent arrays (length M) and scalars worth watching in TensorBoard."""
        out = {"count": self.counts.copy(), "mean_reward": self.mean_rewards()}
        out.update(self._extra_stats())
        return out

    def mean_rewards(self) -> np.ndarray:
        return self.means.copy()

    def set_progress(self, fraction: float) -> None:
        """The fraction of the step budget used so far, told before each `sample`. Only the
        budget-aware selectors use it: `BudgetedD3RB`, and the halving ones when their rungs are
        counted in steps."""

    recommend_window = 10

    def recommend_rule(self) -> str:
        """How `recommend` chooses, in words (summary.json records it)."""
        return (f"the agent with the highest mean normalised return over its last {self.recommend_window} "
                f"episodes, on the selector's current scale")

    def recommend(self) -> int:
        """The agent to keep at the end: the played agent whose last `recommend_window` rewards
        have the highest mean (a learning agent's present, not its average past); ties go to
        the lower index."""
        return self._best_recent(~self.retired)

    def _best_recent(self, mask: np.ndarray) -> int:
        """The agent in `mask` whose last `recommend_window` rewards have the highest mean (ties:
        the lower index; unplayed agents rank last); -1 when `mask` is empty."""
        if not mask.any():
            return -1
        recent = [np.mean(h[-self.recommend_window:]) if h and mask[i] else -np.inf for i, h in enumerate(self.history)]
        return int(np.argmax(recent)) if np.isfinite(recent).any() else int(np.flatnonzero(mask)[0])

    def state_dict(self) -> dict:
        state = {
            "name": self.name,
            "num_agents": self.num_agents,
            "rng": self.rng.bit_generator.state,
            "counts": self.counts.copy(),
            "reward_sums": self.reward_sums.copy(),
            "history": [list(h) for h in self.history],
            "retired": self.retired.copy(),
        }
        for field in self._state_fields:
            value = getattr(self, field)
            state[field] = value.copy() if isinstance(value, np.ndarray) else copy.deepcopy(value)
        return state

    def load_state_dict(self, state: dict) -> None:
        if state.get("name") != self.name or state.get("num_agents") != self.num_agents:
            raise ValueError(
                f"state is for selector {state.get('name')!r} with {state.get('num_agents')} agents, "
                f"this is {self.name!r} with {self.num_agents}"
            )
        self.rng.bit_generator.state = state["rng"]
        self.counts = np.array(state["counts"], dtype=np.int64)
        self.reward_sums = np.array(state["reward_sums"], dtype=np.float64)
        self.history = [list(h) for h in state["history"]]
        self.retired = np.array(state.get("retired", np.zeros(self.num_agents, dtype=bool)), dtype=bool)
        for field in self._state_fields:
            value = state[field]
            setattr(self, field, np.array(value) if isinstance(value, np.ndarray) else copy.deepcopy(value))
        self.means = np.divide(self.reward_sums, self.counts, out=np.zeros(self.num_agents), where=self.counts > 0)
        self.rounds = int(self.counts.sum())
        self._rebuild_caches()

    # -- helpers ---------------------------------------------------------------------
    def _after_update(self, agent: int, reward: float) -> None:
        pass

    def _after_retire(self, agent: int) -> None:
        """Redistribute after `agent` retired; selectors that mask `self.retired` need nothing."""

    def _live(self, values: np.ndarray, fill: float = np.inf) -> np.ndarray:
        """`values` with the retired agents' entries replaced by `fill`."""
        return np.where(self.retired, fill, values) if self.retired.any() else values

    def _rebuild_caches(self) -> None:
        """Recompute state derived from the saved fields, after `load_state_dict` or `resync`."""

    def _after_resync(self) -> None:
        """Recompute the state that sums rewards in its own way, after `resync`."""

    def _extra_stats(self) -> dict:
        return {}

    def _check_agent(self, agent: int) -> int:
        if isinstance(agent, bool) or not isinstance(agent, Integral) or not 0 <= agent < self.num_agents:
            raise ValueError(f"agent must be an integer in [0, {self.num_agents - 1}], got {agent!r}")
        return int(agent)

    def _random_argmin(self, values: np.ndarray) -> int:
        """argmin with ties broken uniformly at random by the seeded RNG."""
        best = values.min()
        slack = 1e-12 * max(1.0, abs(best)) if math.isfinite(best) else 0.0
        ties = np.flatnonzero(values <= best + slack)
        if len(ties) == 1:
            return int(ties[0])
        return int(ties[self.rng.integers(len(ties))])

    def _draw(self, probs: np.ndarray) -> int:
        """One draw from the distribution `probs` by inverting its CDF with the seeded RNG."""
        cdf = np.cumsum(probs)
        i = min(int(np.searchsorted(cdf, self.rng.random() * cdf[-1], side="right")), self.num_agents - 1)
        if self.retired[i]:  # only by rounding at the top of the CDF: the last agent with weight
            i = int(np.flatnonzero(probs > 0)[-1])
        return i

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_agents={self.num_agents}, seed={self.seed})"


class _ConfidenceSelector(Selector):
    """Keeps the width w(n_i) of event E per agent, refreshed only for the agent just updated."""

    def _init_confidence(self, c: float, delta: float) -> None:
        self.c = _check_positive("c", c)
        self.delta = _check_delta(delta)
        self.widths = np.full(self.num_agents, np.inf)

    def _width(self, n: int) -> float:
        """w(n) of event E for one count n >= 1 (the scalar twin of `_confidence_width`)."""
        n = float(n)
        return self.c * math.sqrt(math.log(self.num_agents * max(1.0, math.log(n)) / self.delta) / n)

    def _refresh_width(self, agent: int) -> None:
        self.widths[agent] = self._width(self.counts[agent])

    def _test_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """The per-agent (mean, width) the misspecification tests compare: the cumulative ones here."""
        return self.means, self.widths

    def _rebuild_caches(self) -> None:
        self.widths = _confidence_width(self.counts, self.num_agents, self.c, self.delta)

    def best_lower_bound(self, mask: np.ndarray | None = None) -> float:
        """max_j (mean_j − width_j) of `_test_stats` over played agents (unplayed ones have w = inf)."""
        means, widths = self._test_stats()
        lower = self._live(means - widths, -np.inf)
        if mask is not None:
            lower = np.where(mask, lower, -np.inf)
        return float(lower.max())


class _BalancingSelector(_ConfidenceSelector):
    """Shared by D3RB and ED2RB: regret-coefficient estimates d̂_i (from `d_min`) and balancing
    potentials φ_i; `sample` plays argmin_i φ_i, ties broken at random."""

    _state_fields = ("d_hat", "potentials")

    def __init__(self, num_agents: int, *, seed: int = 0, c: float = 1.0, delta: float = 0.01, d_min: float = 1.0):
        super().__init__(num_agents, seed=seed)
        self._init_confidence(c, delta)
        self.d_min = _check_positive("d_min", d_min)
        self.d_hat = np.full(self.num_agents, self.d_min)
        self.potentials = np.zeros(self.num_agents)

    def sample(self) -> int:
        return self._random_argmin(self._live(self.potentials))

    def _extra_stats(self) -> dict:
        return {"d_hat": self.d_hat.copy(), "potential": self.potentials.copy()}


class D3RB(_BalancingSelector):
    """Doubling Data-Driven Regret Balancing (Dann et al. 2024), Algorithm 1 of arXiv 2512.02214.

    Keeps n_i, u_i, a regret-coefficient estimate d̂_i (starting at `d_min`) and the
    balancing potential φ_i = d̂_i √n_i. `sample` plays argmin_i φ_i. `update(i, r)`
    adds r to u_i, increments n_i, then runs the misspecification test, eq. (12) of arXiv 2512.02214:

        u_i/n_i + w(n_i) + d̂_i √n_i / n_i  <=  max_j ( u_j/n_j - w(n_j) )

    with w(n) = c √(ln(M · max(1, ln n) / δ) / n) (the max(1, ·) guards ln 1 = 0), the max
    taken over agents played at least once. If it triggers, d̂_i doubles. Defaults c = 1,
    δ = 0.01, d_min = 1 follow the authors' reference code.
    """

    name = "d3rb"

    def misspecified(self, agent: int) -> bool:
        """Eq. (12) for `agent` with the current statistics."""
        n = self.counts[agent]
        if n == 0:
            return False
        means, widths = self._test_stats()
        upper = means[agent] + widths[agent] + self.d_hat[agent] / math.sqrt(n)
        return bool(upper <= self.best_lower_bound())

    def _after_update(self, agent: int, reward: float) -> None:
        self._refresh_width(agent)
        if self.misspecified(agent):
            self.d_hat[agent] *= 2.0
        self.potentials[agent] = self.d_hat[agent] * math.sqrt(self.counts[agent])


class BudgetedD3RB(D3RB):
    """D3RB (Algorithm 1 of arXiv 2512.02214) on recent statistics, inside a schedule that knows
    the step budget: warm-up, balance, commit.

    - Warm-up, the first `warmup` fraction of the budget: the agents play in turn and nobody is
      judged. During its first episodes an agent that learns slowly looks hopeless, and d̂_i,
      which only ever doubles, would keep it starved after it has caught up.
    - Balancing: Algorithm 1 (potentials φ_i = d̂_i √n_i over all n_i plays, d̂_i doubling),
      except that in the misspecification test, eq. (12), u_i/n_i and w(n_i) are the mean and
      the width of agent i's most recent min(n_i, `window`) rewards. The paper's cumulative
      mean averages over a learning agent's whole past, so it lags what the agent does now; a
      window tracks the present at the price of a width that stops shrinking at w(window).
    - Commit, the last `commit` fraction: the agent with the best recent mean when the phase
      starts (`recommend`) plays to the end. D3RB minimises regret over the whole run and keeps
      giving misspecified agents about √T plays to the end; a user who keeps one agent wants
      that agent trained for the rest of the budget instead. The choice is not revisited: the
      other agents' recent means stop moving once they stop playing, and a passing dip of the
      committed agent would otherwise hand the budget to a stale one.

    The defaults (c = 0.25, commit 0.2) score best on seeds 1-3 of scripts/selection_benchmark.py
    among the settings whose synthetic climber share is >= 0.8 (docs/results.md, sections 1-2).

    The loop reports the fraction of the step budget used through `set_progress` before each
    `sample` (selection_loop.run_selection does); a caller that never reports progress stays in
    the warm-up, i.e. round robin, so without a budget set warmup = commit = 0 (balancing alone).
    """

    name = "d3rb_budget"
    _state_fields = D3RB._state_fields + ("progress", "committed")

    def __init__(self, num_agents: int, *, seed: int = 0, c: float = 0.25, delta: float = 0.01, d_min: float = 1.0,
                 window: int = 20, warmup: float = 0.1, commit: float = 0.2):
        super().__init__(num_agents, seed=seed, c=c, delta=delta, d_min=d_min)
        if isinstance(window, bool) or not isinstance(window, Integral) or window < 1:
            raise ValueError(f"window must be an integer >= 1 (episodes), got {window!r}")
        for label, value in (("warmup", warmup), ("commit", commit)):
            if isinstance(value, bool) or not isinstance(value, Real) or not 0.0 <= float(value) < 1.0:
                raise ValueError(f"{label} must be a fraction of the budget in [0, 1), got {value!r}")
        if float(warmup) + float(commit) >= 1.0:
            raise ValueError(f"warmup + commit must leave part of the budget to balance, got {warmup} + {commit}")
        self.window = int(window)
        self.recent_means = np.zeros(self.num_agents)
        self.recent_widths = np.full(self.num_agents, np.inf)
        self.warmup, self.commit = float(warmup), float(commit)
        self.progress = 0.0
        self.committed = -1  # the agent chosen when the commit phase started

    def set_progress(self, fraction: float) -> None:
        self.progress = float(fraction)

    def phase(self) -> str:
        if self.progress < self.warmup:
            return "warmup"
        return "commit" if self.progress >= 1.0 - self.commit else "balance"

    def sample(self) -> int:
        phase = self.phase()
        if phase == "warmup":
            return self._random_argmin(self._live(self.counts.astype(np.float64)))
        if phase == "commit":
            if self.committed < 0 or self.retired[self.committed]:
                self.committed = self._best_recent(~self.retired)
            return self.committed
        return super().sample()

    def _refresh_recent(self, agent: int) -> None:
        recent = self.history[agent][-self.window:]
        k = len(recent)
        if k == 0:
            self.recent_means[agent], self.recent_widths[agent] = 0.0, math.inf
            return
        self.recent_means[agent] = math.fsum(recent) / k
        self.recent_widths[agent] = self._width(k)

    def _rebuild_caches(self) -> None:
        super()._rebuild_caches()
        for agent in range(self.num_agents):
            self._refresh_recent(agent)

    def _test_stats(self) -> tuple[np.ndarray, np.ndarray]:
        return self.recent_means, self.recent_widths

    def _after_update(self, agent: int, reward: float) -> None:
        self._refresh_recent(agent)
        if self.phase() == "warmup":  # nobody is judged: keep the statistics, not the test
            self._refresh_width(agent)
            self.potentials[agent] = self.d_hat[agent] * math.sqrt(self.counts[agent])
            return
        super()._after_update(agent, reward)

    def recommend_rule(self) -> str:
        return ("the agent committed to for the last share of the budget, chosen when the commit began as "
                f"the one with the highest mean normalised return over its last {self.recommend_window} episodes")

    def recommend(self) -> int:
        """The committed agent once the commit phase has started (it is the one trained to the
        end); before that, the best recent agent."""
        if self.committed >= 0 and not self.retired[self.committed]:
            return self.committed
        return super().recommend()

    def dropped(self) -> np.ndarray:
        mask = np.zeros(self.num_agents, dtype=bool)
        if self.committed >= 0 and not self.retired[self.committed]:
            mask = ~self.retired
            mask[self.committed] = False
        return mask

    def _extra_stats(self) -> dict:
        return {**super()._extra_stats(), "recent_mean": self.recent_means.copy(),
                "phase": float(("warmup", "balance", "commit").index(self.phase()))}


class SuccessiveHalving(Selector):
    """Successive halving (Jamieson & Talwalkar 2016, Algorithm 1; the inner loop of Hyperband,
    Li et al. 2018).

    Rung k = 0, 1, ..., K has |S_k| survivors (S_0 all M agents, |S_{k+1}| = ⌈|S_k|/η⌉, K the
    first rung with one survivor), and each survivor's share of rung k is η^k times its share of
    rung 0, so rung k takes the fraction |S_k| η^k / Σ_j |S_j| η^j of the budget. In a rung the
    survivors play in turn; at its end only the best ⌈|S_k|/η⌉ survive, ranked by their mean
    normalised return over the episodes they played in that rung (their most recent). The last
    survivor plays to the end.

    `schedule` says what the budget is counted in:
    - "steps" (default): the fraction of the step budget the loop reports through
      `set_progress`, as ASHA counts resources;
    - "rounds": episodes out of `horizon` (the scripts estimate it from the step budget and the
      env's episode limit, a lower bound when episodes end early, so rungs then end too soon).
    """

    name = "successive_halving"
    _state_fields = ("active", "rung", "rung_plays", "progress")
    SCHEDULES = ("steps", "rounds")

    def __init__(self, num_agents: int, *, seed: int = 0, horizon: int = 1000, eta: int = 2, schedule: str = "steps"):
        super().__init__(num_agents, seed=seed)
        if isinstance(horizon, bool) or not isinstance(horizon, Integral) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 (rounds), got {horizon!r}")
        if isinstance(eta, bool) or not isinstance(eta, Integral) or eta < 2:
            raise ValueError(f"eta must be an integer >= 2, got {eta!r}")
        if schedule not in self.SCHEDULES:
            raise ValueError(f"schedule must be one of {', '.join(self.SCHEDULES)}, got {schedule!r}")
        self.horizon, self.eta, self.schedule = int(horizon), int(eta), schedule
        sizes = [self.num_agents]
        while sizes[-1] > 1:
            sizes.append(math.ceil(sizes[-1] / self.eta))
        self.rung_sizes = sizes
        weights = [size * self.eta**k for k, size in enumerate(sizes)]
        self.rung_ends = np.cumsum(weights) / sum(weights)  # fraction of the budget at each rung's end
        r0 = self.horizon / sum(weights)
        self.rung_lengths = [max(1, math.floor(r0 * self.eta**k)) for k in range(len(sizes))]  # "rounds"
        self.active = np.ones(self.num_agents, dtype=bool)
        self.rung = 0
        self.rung_plays = np.zeros(self.num_agents, dtype=np.int64)  # plays in the current rung
        self.progress = 0.0

    def set_progress(self, fraction: float) -> None:
        self.progress = float(fraction)

    def sample(self) -> int:
        if self.schedule == "steps":
            while self.rung < len(self.rung_sizes) - 1 and self.progress >= self.rung_ends[self.rung]:
                self._halve()
        return self._random_argmin(np.where(self.active, self.rung_plays, np.iinfo(np.int64).max).astype(np.float64))

    def _after_update(self, agent: int, reward: float) -> None:
        self.rung_plays[agent] += 1
        if self.schedule != "rounds" or self.rung == len(self.rung_sizes) - 1:
            return
        if np.all(self.rung_plays[self.active] >= self.rung_lengths[self.rung]):
            self._halve()

    def _after_retire(self, agent: int) -> None:
        # a failed agent is eliminated; if it was the last survivor, the best of the rest goes on
        self.active[agent] = False
        if not self.active.any() and (~self.retired).any():
            self.active[self._best_recent(~self.retired)] = True

    def _halve(self) -> None:
        keep = self._keep([int(i) for i in np.flatnonzero(self.active)])
        self.active[:] = False
        self.active[keep] = True
        self.rung += 1
        self.rung_plays[:] = 0

    def _keep(self, survivors: list[int]) -> list[int]:
        """The survivors of this rung's end, best first."""

        def rung_mean(i: int) -> float:
            plays = int(self.rung_plays[i])
            recent = self.history[i][-plays:] if plays else self.history[i][-self.recommend_window:]
            return math.fsum(recent) / len(recent) if recent else -math.inf

        score = {i: rung_mean(i) for i in survivors}
        return sorted(survivors, key=lambda i: (-score[i], i))[: self.rung_sizes[self.rung + 1]]

    def recommend_rule(self) -> str:
        return (f"the surviving agent with the highest mean normalised return over its last "
                f"{self.recommend_window} episodes")

    def recommend(self) -> int:
        """The best survivor by its last `recommend_window` rewards."""
        return self._best_recent(self.active & ~self.retired)

    def dropped(self) -> np.ndarray:
        return ~self.active & ~self.retired

    def _extra_stats(self) -> dict:
        return {"active": self.active.astype(np.float64), "rung": float(self.rung)}


class TrendHalving(SuccessiveHalving):
    """Successive halving that ranks the survivors by where they are heading, not only by where
    they are: a remedy for short-horizon bias (Wu et al. 2018), which successive halving and a
    recent-mean ranking share. An extension beyond arXiv 2512.02214; its budget schedule is
    `SuccessiveHalving`'s (rungs in shares of the step budget, each survivor's share η times its
    share of the rung before).

    At the end of a rung each survivor i gets the forecast

        F_i = min(1, m_i + max(0, s_i − z·se_i) · η·p_i)

    where m_i is the mean of its last `window` rewards, s_i the least-squares slope of its last
    4·`window` rewards against its own play count, se_i that slope's standard error, and η·p_i
    the plays it would get in the next rung (p_i: its plays in this one). The slope counts only
    where it is significantly positive (z standard errors, default 2), so a noisy or flat agent
    is ranked by its recent mean alone; a climbing one by its pessimistic extrapolation over the
    next rung. The best ⌈|S|/η⌉ by F survive (ties: the higher m_i, then the lower index).

    η defaults to 3 (successive halving's 2 would do): with η = 2 the synthetic suite's regret
    stays above the paper's D3RB (experiments 1 and 2: 279 and 272 against 256 and 263); with 3
    it is below (202 and 227), and the late climber keeps every round of the last quarter at
    every delay (docs/synthetic.md).

    Two options, both off by default:
    - `early_stop`: a rung need not be spent on an agent that is already clearly beaten. Once
      the first 1/η of a rung's budget has passed, a survivor is dropped for the rest of the run
      when it is not improving (s − z·se ≤ 0) and its optimistic bound, the mean of its last
      4·`window` rewards plus z standard errors plus its optimistic slope (s + z·se) over one
      more `window`, is below the pessimistic bound (that mean minus z standard errors) of the
      survivor whose pessimistic bound is highest. On well-separated synthetic agents this puts
      the regret below the paper's D3RB's; an agent that stays flat for longer than that first
      1/η of a rung before it climbs is dropped with the rest (docs/synthetic.md).
    - `incumbent`: safe selection around one agent, e.g. a configuration known to work. It is
      never dropped early, and at a rung's end it stays unless the best survivor is ahead with
      confidence (that survivor's pessimistic bound above the incumbent's optimistic one), so a
      run keeps it unless the data say otherwise.
    """

    name = "trend_halving"

    def __init__(self, num_agents: int, *, seed: int = 0, horizon: int = 1000, eta: int = 3, schedule: str = "steps",
                 window: int = 20, z: float = 2.0, early_stop: bool = False, incumbent: int | None = None):
        super().__init__(num_agents, seed=seed, horizon=horizon, eta=eta, schedule=schedule)
        if isinstance(window, bool) or not isinstance(window, Integral) or window < 2:
            raise ValueError(f"window must be an integer >= 2 (episodes), got {window!r}")
        if not isinstance(z, Real) or not math.isfinite(float(z)) or float(z) < 0:
            raise ValueError(f"z must be a finite number >= 0, got {z!r}")
        if not isinstance(early_stop, (bool, np.bool_)):
            raise ValueError(f"early_stop must be true or false, got {early_stop!r}")
        if incumbent is not None and (isinstance(incumbent, bool) or not isinstance(incumbent, Integral)
                                      or not 0 <= incumbent < self.num_agents):
            raise ValueError(f"incumbent must be an agent index in [0, {self.num_agents - 1}], got {incumbent!r}")
        self.window, self.z = int(window), float(z)
        self.early_stop, self.incumbent = bool(early_stop), None if incumbent is None else int(incumbent)

    def trend(self, agent: int) -> tuple[float, float, float]:
        """(recent mean m, slope s, its standard error se) of `agent`'s rewards; s = se = 0 with
        fewer than 8 rewards."""
        history = self.history[agent]
        if not history:
            return -math.inf, 0.0, 0.0
        m = math.fsum(history[-self.window:]) / len(history[-self.window:])
        return (m, *_slope_and_error(history[-4 * self.window:]))

    def forecast(self, agent: int) -> float:
        m, slope, se = self.trend(agent)
        if not math.isfinite(m):
            return m
        lookahead = self.eta * max(1, int(self.rung_plays[agent]))
        return min(1.0, m + max(0.0, slope - self.z * se) * lookahead)

    def _keep(self, survivors: list[int]) -> list[int]:
        """The best ⌈|S|/η⌉ survivors by forecast (ties: the higher recent mean, then the lower
        index), best first; the incumbent takes the last place unless the best is ahead of it
        with confidence."""
        key = {i: (-self.forecast(i), -self.trend(i)[0], i) for i in survivors}
        kept = sorted(survivors, key=lambda i: key[i])[: self.rung_sizes[self.rung + 1]]
        keeper = self.incumbent
        if keeper is not None and keeper in survivors and keeper not in kept:
            if not self.bounds(kept[0])[0] > self.bounds(keeper)[1]:
                kept[-1] = keeper
        return kept

    def bounds(self, agent: int) -> tuple[float, float, bool]:
        """(pessimistic bound, optimistic bound, still improving) of `agent`, on its last
        4·`window` rewards: their mean ∓ z standard errors, the optimistic one plus the
        optimistic slope over one more `window`, and whether the slope is z standard errors above 0."""
        recent = self.history[agent][-4 * self.window:]
        mean, width = _mean_and_width(recent, self.z)
        slope, se = _slope_and_error(recent)
        return mean - width, mean + width + max(0.0, slope + self.z * se) * self.window, slope - self.z * se > 0

    def _after_update(self, agent: int, reward: float) -> None:
        super()._after_update(agent, reward)
        if self.early_stop:
            self._drop_beaten()

    def _drop_beaten(self) -> None:
        live = [int(i) for i in np.flatnonzero(self.active & ~self.retired)]
        if len(live) < 2:
            return
        if self.schedule == "steps":
            start = self.rung_ends[self.rung - 1] if self.rung else 0.0
            if self.progress < start + (self.rung_ends[self.rung] - start) / self.eta:
                return
        elif self.rung_plays[live].max() < self.rung_lengths[self.rung] / self.eta:
            return
        ready = [i for i in live if self.rung_plays[i] >= self.window]
        if len(ready) < 2:
            return
        bounds = {i: self.bounds(i) for i in ready}
        leader = max(ready, key=lambda i: (bounds[i][0], -i))
        for i in ready:
            if i not in (leader, self.incumbent) and not bounds[i][2] and bounds[i][1] < bounds[leader][0]:
                self.active[i] = False

    def _extra_stats(self) -> dict:
        # 0 while unplayed, like mean_reward: a NaN would break the equality of resumed runs' scalars
        forecasts = [self.forecast(i) if self.history[i] else 0.0 for i in range(self.num_agents)]
        return {**super()._extra_stats(), "forecast": np.asarray(forecasts, dtype=np.float64)}


class ED2RB(_BalancingSelector):
    """Estimating Data-Driven Regret Balancing (Dann et al. 2024), Algorithm 3 of arXiv 2512.02214.

    After each update of agent i it estimates the regret coefficient directly,

        d̂_i = max(d_min, √n_i · (max_j LCB_j − UCB_i)),  LCB_j = u_j/n_j − w(n_j),
        UCB_i = u_i/n_i + w(n_i),

    with the same width w as D3RB, and moves the potential at most by a factor 2:
    φ_i = clip(d̂_i √n_i, φ_i, 2 φ_i). At an agent's first play φ_i = 0 would freeze the
    clip at 0, so there φ_i is set to d̂_i √n_i directly. `sample` plays argmin_i φ_i.
    """

    name = "ed2rb"

    def _after_update(self, agent: int, reward: float) -> None:
        self._refresh_width(agent)
        root_n = math.sqrt(self.counts[agent])
        gap = self.best_lower_bound() - (self.means[agent] + self.widths[agent])
        self.d_hat[agent] = max(self.d_min, root_n * gap)
        target = self.d_hat[agent] * root_n
        old = self.potentials[agent]
        self.potentials[agent] = target if self.counts[agent] == 1 else min(max(target, old), 2.0 * old)


class ClassicBalancing(_ConfidenceSelector):
    """Regret bound balancing and elimination (Pacchiano et al. 2020), Algorithm 4 of arXiv 2512.02214.

    Each agent carries a putative regret bound R_i(n) = d_i √n with user-given multipliers
    d_i (default 1). `sample` plays the active agent with the smallest bound. After every
    update each active agent k is tested with its theoretical bound, eq. (26) of arXiv 2512.02214:

        u_k/n_k + R_k(n_k)/n_k + w(n_k)  <=  max_j ( u_j/n_j − w(n_j) )

    (the appendix pseudo-code's R/n^i is read as R/n^k), max over active agents played at
    least once, and eliminated if it fails. The last active agent is never eliminated.
    """

    name = "classic"
    _state_fields = ("active",)

    def __init__(self, num_agents: int, *, seed: int = 0, c: float = 1.0, delta: float = 0.01, multipliers=None):
        super().__init__(num_agents, seed=seed)
        self._init_confidence(c, delta)
        if multipliers is None:
            multipliers = np.ones(self.num_agents)
        multipliers = np.asarray(multipliers, dtype=np.float64)
        if multipliers.shape != (self.num_agents,) or not np.all(np.isfinite(multipliers)) or np.any(multipliers <= 0):
            raise ValueError(f"multipliers must be {self.num_agents} finite numbers > 0, got {multipliers.tolist()}")
        self.multipliers = multipliers
        self.active = np.ones(self.num_agents, dtype=bool)

    def bounds(self) -> np.ndarray:
        return self.multipliers * np.sqrt(self.counts)

    def sample(self) -> int:
        return self._random_argmin(np.where(self.active, self.bounds(), np.inf))

    def _after_update(self, agent: int, reward: float) -> None:
        self._refresh_width(agent)
        best_lower = self.best_lower_bound(self.active)
        # R_k(n_k)/n_k = d_k/√n_k; unplayed agents have w = inf and are never eliminated.
        upper = self.means + self.widths + self.multipliers / np.sqrt(np.maximum(self.counts, 1))
        for k in np.flatnonzero(self.active & (upper <= best_lower)):
            if self.active.sum() == 1:
                break
            self.active[k] = False

    def _after_retire(self, agent: int) -> None:
        # eliminated for good; if no active agent is left, the ones eliminated by the test return
        self.active[agent] = False
        if not self.active.any():
            self.active = ~self.retired

    def dropped(self) -> np.ndarray:
        return ~self.active & ~self.retired

    def _extra_stats(self) -> dict:
        return {"active": self.active.astype(np.float64), "bound": self.bounds().astype(np.float64)}


class Corral(Selector):
    """CORRAL (Agarwal et al. 2017, Algorithm 1) with its Log-Barrier-OMD step (their Algorithm 2);
    Algorithm 6 of arXiv 2512.02214.

    Plays i ~ p̄, where p̄ = (1 − γ) p + γ/M with γ = 1/T. The played agent's loss 1 − r
    is importance weighted, ℓ = (1 − r)/p̄_i e_i, and p is updated by log-barrier OMD:
    1/p'_j = 1/p_j + η_j (ℓ_j − λ), with the normaliser λ found by binary search so that
    Σ p'_j = 1. Whenever 1/p̄_j exceeds its threshold ρ_j (initially 2M), ρ_j = 2/p̄_j and
    η_j is multiplied by β = e^{1/ln T}. `horizon` is T in rounds; `eta` defaults to 1/√T.

    `resync` puts its statistics (u_i, n_i) on the new scale but leaves p as it is: the OMD
    iterate depends on the whole path of importance weights, which cannot be re-played.
    """

    name = "corral"
    _state_fields = ("probs", "mixed_probs", "etas", "thresholds")

    def __init__(self, num_agents: int, *, seed: int = 0, horizon: int = 1000, eta: float | None = None):
        super().__init__(num_agents, seed=seed)
        if isinstance(horizon, bool) or not isinstance(horizon, Integral) or horizon < 2:
            raise ValueError(f"horizon must be an integer >= 2 (rounds), got {horizon!r}")
        self.horizon = int(horizon)
        eta = 1.0 / math.sqrt(self.horizon) if eta is None else _check_positive("eta", eta)
        self.gamma = 1.0 / self.horizon
        self.beta = math.exp(1.0 / math.log(self.horizon))
        self.probs = np.full(self.num_agents, 1.0 / self.num_agents)
        self.mixed_probs = self.probs.copy()
        self.etas = np.full(self.num_agents, eta)
        self.thresholds = np.full(self.num_agents, 2.0 * self.num_agents)

    def sample(self) -> int:
        return self._draw(self.mixed_probs)

    def _after_update(self, agent: int, reward: float) -> None:
        loss = (1.0 - reward) / self.mixed_probs[agent]
        self.probs = self._log_barrier_omd(agent, loss)
        live = ~self.retired
        self.mixed_probs = (1.0 - self.gamma) * self.probs + self.gamma / live.sum()
        if not live.all():
            self.mixed_probs[~live] = 0.0
        with np.errstate(divide="ignore"):  # a retired agent's 1/0 = inf is never below its threshold
            grown = live & (1.0 / self.mixed_probs > self.thresholds)
        self.thresholds[grown] = 2.0 / self.mixed_probs[grown]
        self.etas[grown] *= self.beta

    def _log_barrier_omd(self, agent: int, loss: float) -> np.ndarray:
        # over the agents still in play: a retired agent keeps probability 0
        live = ~self.retired
        etas = self.etas[live]
        inv_p = 1.0 / self.probs[live]
        losses = np.zeros(self.num_agents)
        losses[agent] = loss
        # Σ_j 1/(1/p_j + η_j(ℓ_j − λ)) increases in λ up to its first pole; at λ = min ℓ = 0 it
        # is <= 1, so the root lies in [0, min(max ℓ, first pole)).
        offsets = inv_p + etas * losses[live]
        lo, hi = 0.0, min(loss, float((offsets / etas).min()))
        tolerance = 1e-9 * max(1.0, hi)
        while hi - lo > tolerance:
            lam = 0.5 * (lo + hi)
            # lam < hi <= first pole, so every denominator is positive here.
            if (1.0 / (offsets - etas * lam)).sum() > 1.0:
                hi = lam
            else:
                lo = lam
        new_probs = np.zeros(self.num_agents)
        new_probs[live] = 1.0 / (offsets - etas * lo)
        # lo keeps Σ p' <= 1 within the tolerance; renormalising removes that last sliver.
        return new_probs / new_probs.sum()

    def _after_retire(self, agent: int) -> None:
        # renormalise p over the rest; the γ-mixing spreads only over the agents still in play
        live = ~self.retired
        if not live.any():
            return
        self.probs = np.where(live, self.probs, 0.0)
        self.probs = self.probs / self.probs.sum()
        self.mixed_probs = np.where(live, (1.0 - self.gamma) * self.probs + self.gamma / live.sum(), 0.0)

    def _extra_stats(self) -> dict:
        return {"prob": self.mixed_probs.copy(), "eta": self.etas.copy()}


class EXP3(Selector):
    """EXP3 with loss-based importance-weighted estimates and an anytime learning rate
    (Bubeck & Cesa-Bianchi 2012, Section 3.1, Theorem 3.1), Algorithm 5 of arXiv 2512.02214.

    p_t ∝ exp(−η_t L̃_i) with L̃_i the cumulative estimated loss, ℓ̃_i = (1 − r)/p_{t,i} for
    the played agent, and η_t = √(ln M / (t M)). It samples i ~ p_t: the appendix
    pseudo-code's "argmax" is a slip, EXP3 is randomised.
    """

    name = "exp3"
    _state_fields = ("loss_estimates", "probs", "play_probs")

    def __init__(self, num_agents: int, *, seed: int = 0):
        super().__init__(num_agents, seed=seed)
        self.loss_estimates = np.zeros(self.num_agents)
        self.probs = np.full(self.num_agents, 1.0 / self.num_agents)
        self.play_probs: list[list[float]] = [[] for _ in range(self.num_agents)]  # p_{t,i} of each play

    def learning_rate(self) -> float:
        t = self.rounds + 1
        return math.sqrt(math.log(max(self.num_agents, 2)) / (t * self.num_agents))

    def sample(self) -> int:
        return self._draw(self.probs)

    def _after_update(self, agent: int, reward: float) -> None:
        self.play_probs[agent].append(float(self.probs[agent]))
        self.loss_estimates[agent] += (1.0 - reward) / self.probs[agent]
        self._refresh_probs()

    def _refresh_probs(self) -> None:
        live = ~self.retired
        if not live.any():
            return
        logits = -self.learning_rate() * (self.loss_estimates - self.loss_estimates[live].min())
        weights = self._live(np.exp(np.minimum(logits, 0.0) if not live.all() else logits), 0.0)
        self.probs = weights / weights.sum()

    def _after_retire(self, agent: int) -> None:
        self._refresh_probs()

    def _after_resync(self) -> None:
        # the estimates Σ (1 − r)/p over each agent's plays, with the rewards as they are now
        self.loss_estimates = np.array([
            math.fsum((1.0 - r) / p for r, p in zip(h, probs)) for h, probs in zip(self.history, self.play_probs)
        ])
        self._refresh_probs()

    def _extra_stats(self) -> dict:
        return {"prob": self.probs.copy()}


class UCB(Selector):
    """UCB, Algorithm 7 of arXiv 2512.02214: index μ_i + √(2 ln(1/δ) / n_i), play the argmax.
    Every agent is played once first (unplayed agents have an infinite index)."""

    name = "ucb"

    def __init__(self, num_agents: int, *, seed: int = 0, delta: float = 0.01):
        super().__init__(num_agents, seed=seed)
        self.delta = _check_delta(delta)

    def indices(self) -> np.ndarray:
        bonus = np.full(self.num_agents, np.inf)
        played = self.counts > 0
        bonus[played] = np.sqrt(2.0 * math.log(1.0 / self.delta) / self.counts[played])
        return self.means + bonus

    def sample(self) -> int:
        return self._random_argmin(self._live(-self.indices()))

    def _extra_stats(self) -> dict:
        idx = self.indices()
        # TensorBoard cannot plot inf; unplayed agents show a NaN gap instead.
        return {"index": np.where(np.isfinite(idx), idx, np.nan)}


class RoundRobin(Selector):
    """Cycles 0, 1, ..., M−1, 0, ...: the compute-equivalent of a grid search that gives every
    configuration 1/M of the budget."""

    name = "round_robin"

    def sample(self) -> int:
        if not self.retired.any():
            return self.rounds % self.num_agents
        # in turn over the rest: the agent with the fewest plays, the lower index first
        return int(np.argmin(self._live(self.counts.astype(np.float64))))


class Fixed(Selector):
    """Always plays `agent`: the paper's solo runs through the same code path."""

    name = "fixed"

    def __init__(self, num_agents: int, *, seed: int = 0, agent: int = 0):
        super().__init__(num_agents, seed=seed)
        if isinstance(agent, bool) or not isinstance(agent, Integral) or not 0 <= agent < self.num_agents:
            raise ValueError(f"fixed agent must be an integer in [0, {self.num_agents - 1}], got {agent!r}")
        self.agent = int(agent)

    def available(self) -> np.ndarray:
        mask = np.zeros(self.num_agents, dtype=bool)
        mask[self.agent] = not self.retired[self.agent]
        return mask

    def sample(self) -> int:
        if self.retired[self.agent]:
            raise ValueError(f"the fixed agent {self.agent} is retired: there is nothing left to play")
        return self.agent


class HeldOutChoice(Selector):
    """Not a bandit: the choice is made where the updates are, on evidence from the data.

    Under ppo_mujoco_modsel.py's --shared-policy, every live update rule makes its update from
    the same rollout and the one applied is chosen by comparing them on a held-out part of it
    (ppo_shared_policy.HeldOutComparison); `choose(i)` records that decision here. `sample()`
    returns the rule whose update made the policy now playing, so each round (one episode) is
    credited to it, and the rounds' returns are the run's return curve as with any selector.
    The selector itself compares nothing: `recommend` is the rule applied most often over the
    last half of the decisions. Until the first decision, the first live agent plays."""

    name = "holdout"
    _state_fields = ("choices",)

    def __init__(self, num_agents: int, *, seed: int = 0):
        super().__init__(num_agents, seed=seed)
        self.choices: list[int] = []  # the rule applied at each update, in order

    def choose(self, agent: int) -> None:
        """The comparison applied agent `agent`'s update: it plays until the next decision."""
        self.choices.append(self._check_agent(agent))

    def sample(self) -> int:
        live = np.flatnonzero(~self.retired)
        if len(live) == 0:
            raise ValueError("every agent is retired: there is nothing left to play")
        if self.choices and not self.retired[self.choices[-1]]:
            return self.choices[-1]
        return int(live[0])

    def recommend_rule(self) -> str:
        return "the update rule applied most often over the last half of the held-out comparisons"

    def recommend(self) -> int:
        if self.retired.all():
            return -1
        last_half = self.choices[len(self.choices) // 2:]
        applied = np.bincount(np.asarray(last_half, dtype=np.int64), minlength=self.num_agents).astype(np.float64)
        if not applied.any():
            return self._best_recent(~self.retired)
        return int(np.argmax(self._live(applied, fill=-1.0)))


SELECTORS: dict[str, type[Selector]] = {
    cls.name: cls
    for cls in (D3RB, BudgetedD3RB, ED2RB, ClassicBalancing, Corral, EXP3, UCB, SuccessiveHalving, TrendHalving,
                RoundRobin, Fixed, HeldOutChoice)
}


def selector_param_names(name: str) -> set[str]:
    """The keyword parameters `make_selector(name, ...)` accepts besides `seed`."""
    cls = _selector_class(name)
    params = inspect.signature(cls.__init__).parameters
    return {p for p, v in params.items() if v.kind is inspect.Parameter.KEYWORD_ONLY and p != "seed"}


def _selector_class(name: str) -> type[Selector]:
    if name not in SELECTORS:
        raise ValueError(f"unknown selector {name!r}; valid choices: {', '.join(SELECTORS)}")
    return SELECTORS[name]


def make_selector(name: str, num_agents: int, *, seed: int = 0, **params) -> Selector:
    """Build selector `name` over `num_agents` agents. Raises ValueError on an unknown name,
    an unknown parameter or an invalid value, listing the valid choices."""
    cls = _selector_class(name)
    allowed = selector_param_names(name)
    unknown = sorted(set(params) - allowed)
    if unknown:
        valid = ", ".join(sorted(allowed)) or "none"
        raise ValueError(f"unknown parameter(s) {', '.join(unknown)} for selector {name!r}; valid: {valid}")
    return cls(num_agents, seed=seed, **params)


def observe_return(selector: Selector, normalizer: "ReturnNormalizer", agent: int, raw_return: float) -> float:
    """Algorithm 2's update step (arXiv 2512.02214): normalise agent's raw episodic return and
    update the selector with it. When a one-scale normaliser's range moves, the selector's earlier
    rewards are first re-normalised with the new range. Returns the reward passed to `update`."""
    reward = normalizer(raw_return, agent)
    if normalizer.rescaled:
        selector.resync(normalizer.rewards(selector.num_agents, skip_last_of=agent))
    selector.update(agent, reward)
    return reward


UNTESTED_SHARE = 0.5  # of the recommended agent's steps (or plays): an agent ruled out with fewer is "untested"


def recommendation_certainty(selector: Selector, window: int = 20, z: float = 2.0,
                             agent_steps: Sequence[int] | None = None) -> dict:
    """How sure the selector's recommendation is, on its own statistics at the end of a run.

    For every played agent that is not retired: m_i, the mean of its last `window` rewards,
    w_i = z·sd_i/√n_i their interval, and s_i ± se_i the least-squares slope of its last
    4·`window` rewards against its play count. An agent is still improving when s_i − z·se_i > 0.
    Another agent i is ruled out only when all of these hold:
      - it is not still improving (an agent dropped while climbing has not shown where it stops);
      - its optimistic estimate, m_i + w_i + max(0, s_i + z·se_i)·window (its interval, and the
        curve fit's optimistic slope over one more window), is below the recommended agent's
        pessimistic one, m_r − w_r;
      - and below the recommended agent's pessimistic estimate after the same number of plays as
        i had (its `window` rewards up to play n_i): the recommendation was ahead at equal
        experience, not only after more of it.
    Every other agent is a contender. An agent that never played is untested, and so is a ruled-out one that had fewer than
    `UNTESTED_SHARE` of the recommended agent's environment steps (`agent_steps`; its plays when
    they are not given) is also listed as untested: it was left
    before the stretch of learning in which the recommendation pulled ahead, so a late bloomer
    among the untested cannot be ruled out (on the benchmark, every wrong "separated" of the
    earlier rule was of this kind). The recommendation is separated when there is no contender
    and no untested agent. An extension beyond arXiv 2512.02214 (docs/results.md §1 measures how
    often "separated" is right).
    """
    recommended = selector.recommend()
    played = [i for i, history in enumerate(selector.history) if history and not selector.retired[i]]
    if recommended < 0 or recommended not in played:
        stats, _ = _contenders(selector.history, None, played, window, z)
        return {"recommended": None, "separated": False, "contenders": [], "untested": [],
                "agents": {str(i): st for i, st in stats.items()}, "rule": "nothing to recommend"}
    stats, contenders = _contenders(selector.history, recommended, played, window, z)
    experience = ([len(h) for h in selector.history] if agent_steps is None else [int(n) for n in agent_steps])
    # an agent that never played (and is not retired) has no history to rule it out with
    never_played = [i for i, history in enumerate(selector.history) if not history and not selector.retired[i]]
    untested = sorted([i for i in played if i != recommended and i not in contenders
                       and experience[i] < UNTESTED_SHARE * experience[recommended]] + never_played)
    return {"recommended": recommended, "separated": not contenders and not untested, "contenders": contenders,
            "untested": untested, "never_played": never_played,
            "recommended_improving": stats[recommended]["improving"],
            "contenders_improving": [i for i in contenders if stats[i]["improving"]],
            "agents": {str(i): st for i, st in stats.items()},
            "rule": (f"an agent is ruled out when it was no longer improving and its mean of its last {window} "
                     f"normalised returns plus {z:g} standard errors, plus its optimistic slope (+{z:g} s.e.) over "
                     f"{window} more plays, stays below the recommended agent's mean minus {z:g} standard errors, "
                     f"both now and after as many plays as it had; one ruled out with under {UNTESTED_SHARE:g} of the "
                     f"recommended agent's {'plays' if agent_steps is None else 'steps'} is untested")}


def _contenders(history: list[list[float]], best: int | None, agents: list[int], window: int,
                z: float) -> tuple[dict[int, dict], list[int]]:
    """The statistics of `recommendation_certainty` for `agents` (each with rewards), and those
    of them that `best` has not ruled out (none when best is None)."""
    stats = {}
    for i in agents:
        mean, width = _mean_and_width(history[i][-window:], z)
        slope, se = _slope_and_error(history[i][-4 * window:])
        stats[i] = {"mean": mean, "width": width, "slope": slope, "slope_se": se, "plays": len(history[i]),
                    "improving": bool(slope - z * se > 0),
                    "optimistic": mean + width + max(0.0, slope + z * se) * window,
                    "pessimistic": mean - width}
    if best is None:
        return stats, []
    floor = stats[best]["pessimistic"]
    contenders = []
    for i, st in stats.items():
        if i == best:
            continue
        equal = min(st["plays"], len(history[best]))  # an agent played more than the best: its whole run
        then, then_width = _mean_and_width(history[best][max(0, equal - window):equal], z)
        st["recommended_pessimistic_at_equal_plays"] = then - then_width
        if st["improving"] or st["optimistic"] >= min(floor, then - then_width):
            contenders.append(i)
    return stats, contenders


def _mean_and_width(values, z: float) -> tuple[float, float]:
    """Mean of `values` and z standard errors of it (infinite for fewer than two values)."""
    v = np.asarray(values, dtype=np.float64)
    width = z * float(v.std(ddof=1)) / math.sqrt(len(v)) if len(v) >= 2 else math.inf
    return float(v.mean()), width


NORMALIZATIONS = ("minmax", "quantile", "arrival")


class ReturnNormalizer:
    """Maps a raw episodic return to the [0, 1] reward the selectors take.

    - Fixed range, `ReturnNormalizer(low, high)`: (R − low)/(high − low), clipped to [0, 1].
      The map never changes, so every reward is on one scale; returns outside the range
      saturate at 0 or 1, hiding differences there.
    - Adaptive range (`mode`), from the raw returns of all agents seen so far, this one included:
      - "minmax" (default): low, high = their min and max. Whenever the range moves, every
        earlier reward is re-normalised with it (`rescaled` turns True and `rewards()` gives
        them), so a selector's u_i/n_i is a mean on the scale that holds now. The map is
        affine and nothing is clipped, so this equals normalising all raw returns with the
        final range.
      - "quantile": low, high = the `quantile` and 1 − `quantile` quantiles, so that one lucky
        or disastrous episode does not stretch the range; returns outside are clipped. Also
        re-normalised on one scale.
      - "arrival": min/max, but each reward keeps the range known when it arrived; it is the
        paper's normalisation (arXiv 2512.02214, Algorithm 2). Early rewards, scored against
        a narrow range, stay in u_i on their own scale for ever.
      While the range is degenerate (all returns so far equal) the reward is 0.5.

    Negative returns are fine. NaN or infinite returns raise ValueError naming the agent.
    """

    def __init__(self, low: float | None = None, high: float | None = None, *, mode: str = "minmax",
                 quantile: float = 0.05):
        if (low is None) != (high is None):
            raise ValueError("give both low and high for a fixed return range, or neither for an adaptive one")
        if low is not None:
            if not (math.isfinite(low) and math.isfinite(high)) or not low < high:
                raise ValueError(f"return range needs finite low < high, got ({low!r}, {high!r})")
        if mode not in NORMALIZATIONS:
            raise ValueError(f"unknown return normalisation {mode!r}; valid choices: {', '.join(NORMALIZATIONS)}")
        if not 0.0 <= quantile < 0.5:
            raise ValueError(f"quantile must be in [0, 0.5), got {quantile!r}")
        self.fixed = low is not None
        self.mode = "fixed" if self.fixed else mode
        self.quantile = float(quantile)
        self.low = float(low) if low is not None else math.inf
        self.high = float(high) if high is not None else -math.inf
        self.raw: list[list[float]] = []  # every agent's raw returns, in play order
        self.rescaled = False  # the last call moved the range of a one-scale mode

    @property
    def one_scale(self) -> bool:
        return self.mode in ("minmax", "quantile")

    def _scale(self, values):
        span = self.high - self.low
        if span <= 0.0:
            return np.full(np.shape(values), 0.5) if np.ndim(values) else 0.5
        scaled = (np.asarray(values, dtype=np.float64) - self.low) / span
        return np.clip(scaled, 0.0, 1.0) if np.ndim(values) else min(1.0, max(0.0, float(scaled)))

    def __call__(self, raw_return: float, agent: int) -> float:
        try:
            value = float(raw_return)
        except (TypeError, ValueError):
            raise ValueError(f"agent {agent} returned a non-numeric episodic return {raw_return!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"agent {agent} returned a non-finite episodic return ({value}); check the env and the agent")
        while len(self.raw) <= agent:
            self.raw.append([])
        had_returns = any(self.raw)
        self.raw[agent].append(value)
        old = (self.low, self.high)
        if self.mode in ("minmax", "arrival"):
            self.low, self.high = min(self.low, value), max(self.high, value)
        elif self.mode == "quantile":
            every = np.concatenate([np.asarray(r) for r in self.raw])
            self.low, self.high = (float(q) for q in np.quantile(every, [self.quantile, 1.0 - self.quantile]))
        self.rescaled = self.one_scale and had_returns and (self.low, self.high) != old
        return self._scale(value)

    def rewards(self, num_agents: int, skip_last_of: int | None = None) -> list[np.ndarray]:
        """Each agent's rewards so far on the current scale, in play order; `skip_last_of`
        leaves out that agent's newest one (the reward about to be passed to `update`)."""
        out = []
        for i in range(num_agents):
            raw = self.raw[i] if i < len(self.raw) else []
            if i == skip_last_of:
                raw = raw[:-1]
            out.append(self._scale(np.asarray(raw, dtype=np.float64)) if raw else np.zeros(0))
        return out

    def state_dict(self) -> dict:
        return {"fixed": self.fixed, "mode": self.mode, "quantile": self.quantile, "low": self.low,
                "high": self.high, "raw": [list(r) for r in self.raw]}

    def load_state_dict(self, state: dict) -> None:
        self.fixed, self.mode = bool(state["fixed"]), str(state["mode"])
        self.quantile, self.low, self.high = float(state["quantile"]), float(state["low"]), float(state["high"])
        self.raw = [list(r) for r in state["raw"]]
        self.rescaled = False
