"""Synthetic base learners: stand-ins for RL agents whose expected reward is a known function of
their own number of plays n, so every selector's regret and allocation can be measured exactly.

Each learner exposes
  mean(n)      expected reward at its n-th play (n >= 1), in [0, 1];
  play(rng)    advances its own play counter n, returns a reward in [0, 1] with mean mean(n)
               (stores that mean in `last_mean`, so callers can add up pseudo-regret exactly);
  reset(rng)   starts a new trial (play counter back to 0; a FailingLearner redraws its fate);
  v_star       the best expected reward it can ever reach (sup over n of mean(n));
  expected_regret(n, v_star=None)  sum over plays k = 1..n of (v_star - mean(k)).

Rewards are Bernoulli(mean) by default, or a Gaussian around the mean clipped to [0, 1]
(noise="gaussian", sigma=...); clipping shifts the mean slightly near 0 and 1, Bernoulli never does.
"""

import math

import numpy as np

NOISE_KINDS = ("bernoulli", "gaussian")


class SyntheticLearner:
    """Common bookkeeping: the play counter, the reward noise and the regret helper."""

    def __init__(self, noise: str = "bernoulli", sigma: float = 0.1):
        if noise not in NOISE_KINDS:
            raise ValueError(f"noise must be one of {', '.join(NOISE_KINDS)}, got {noise!r}")
        if not sigma >= 0:
            raise ValueError(f"sigma must be >= 0, got {sigma}")
        self.noise = noise
        self.sigma = float(sigma)
        self.plays = 0
        self.last_mean = float("nan")

    def mean(self, n: int) -> float:
        raise NotImplementedError

    @property
    def v_star(self) -> float:
        raise NotImplementedError

    def reset(self, rng: np.random.Generator) -> None:
        self.plays = 0
        self.last_mean = float("nan")

    def play(self, rng: np.random.Generator) -> float:
        self.plays += 1
        m = self.mean(self.plays)
        self.last_mean = m
        if self.noise == "bernoulli":
            return 1.0 if rng.random() < m else 0.0
        return min(1.0, max(0.0, m + self.sigma * rng.standard_normal()))

    def expected_regret(self, n: int, v_star: float | None = None) -> float:
        """Pseudo-regret of n solo plays: n * v_star - sum_{k=1..n} mean(k)."""
        v = self.v_star if v_star is None else v_star
        return math.fsum(v - self.mean(k) for k in range(1, n + 1))

    def mean_curve(self, n: int) -> np.ndarray:
        """Expected rewards of plays 1..n, as an array."""
        return np.array([self.mean(k) for k in range(1, n + 1)])


class RegretCoefficientLearner(SyntheticLearner):
    """Expected reward v_star - d * (sqrt(n) - sqrt(n - 1)): its cumulative regret after n plays is
    exactly d * sqrt(n), i.e. a well-specified learner with regret coefficient d."""

    def __init__(self, d: float, v_star: float = 0.9, **noise_kwargs):
        super().__init__(**noise_kwargs)
        if not 0.0 <= v_star <= 1.0:
            raise ValueError(f"v_star must be in [0, 1], got {v_star}")
        if not 0.0 <= d <= v_star:
            # the first play's mean is v_star - d, which must stay a valid reward probability
            raise ValueError(f"d must be in [0, v_star={v_star}], got {d}")
        self.d = float(d)
        self._v_star = float(v_star)

    def mean(self, n: int) -> float:
        return self._v_star - self.d * (math.sqrt(n) - math.sqrt(n - 1))

    @property
    def v_star(self) -> float:
        return self._v_star

    def __repr__(self) -> str:
        return f"RegretCoefficientLearner(d={self.d}, v_star={self._v_star})"


class LearningCurveLearner(SyntheticLearner):
    """Expected reward lo + (hi - lo) * (1 - exp(-(n - delay)/tau)) once n > delay, lo before.

    With hi below the suite's v* it plateaus (misspecified: regret grows linearly); with a delay
    it is a late climber that looks hopeless for its first `delay` plays."""

    def __init__(self, lo: float, hi: float, tau: float, delay: int = 0, **noise_kwargs):
        super().__init__(**noise_kwargs)
        if not (0.0 <= lo <= 1.0 and 0.0 <= hi <= 1.0):
            raise ValueError(f"lo and hi must be in [0, 1], got lo={lo}, hi={hi}")
        if not tau > 0:
            raise ValueError(f"tau must be > 0, got {tau}")
        if delay < 0:
            raise ValueError(f"delay must be >= 0, got {delay}")
        self.lo, self.hi, self.tau, self.delay = float(lo), float(hi), float(tau), int(delay)

    def mean(self, n: int) -> float:
        if n <= self.delay:
            return self.lo
        return self.lo + (self.hi - self.lo) * (1.0 - math.exp(-(n - self.delay) / self.tau))

    @property
    def v_star(self) -> float:
        return max(self.lo, self.hi)

    def __repr__(self) -> str:
        return f"LearningCurveLearner(lo={self.lo}, hi={self.hi}, tau={self.tau}, delay={self.delay})"


class FailingLearner(SyntheticLearner):
    """With probability gamma, drawn once per trial in reset(), the run fails and follows the bad
    curve for the whole trial; otherwise it follows the good one (a seed-sensitive RL agent)."""

    def __init__(self, good: SyntheticLearner, bad: SyntheticLearner, gamma: float, **noise_kwargs):
        super().__init__(**noise_kwargs)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.good, self.bad, self.gamma = good, bad, float(gamma)
        self.failed = False

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self.failed = bool(rng.random() < self.gamma)

    def mean(self, n: int) -> float:
        return (self.bad if self.failed else self.good).mean(n)

    @property
    def v_star(self) -> float:
        # what the learner can reach when its seed is good: the v* of self-model selection
        return max(self.good.v_star, self.bad.v_star)

    def __repr__(self) -> str:
        return f"FailingLearner(gamma={self.gamma}, good={self.good!r}, bad={self.bad!r})"


def well_separated_suites():
    """Agents that are apart from their first plays: plateaus, and curves that reach theirs fast."""
    return {
        "3 plateaus 0.9/0.6/0.3": [LearningCurveLearner(lo=p, hi=p, tau=1) for p in (0.9, 0.6, 0.3)],
        "5 plateaus 0.9 ... 0.1": [LearningCurveLearner(lo=p, hi=p, tau=1) for p in (0.9, 0.7, 0.5, 0.3, 0.1)],
        "3 curves 0 -> 0.9/0.6/0.3": [LearningCurveLearner(lo=0.0, hi=p, tau=30) for p in (0.9, 0.6, 0.3)],
        "2 plateaus 0.8/0.4": [LearningCurveLearner(lo=p, hi=p, tau=1) for p in (0.8, 0.4)],
    }
