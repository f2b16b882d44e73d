"""--shared-policy for ppo_mujoco_modsel.py (the default): one PPO policy, and every candidate a
PPOBaseAgent that trains it with an update rule of its own (its flags, its step size, its Adam
moments). Each round the selector picks the rule that makes the next update; with --selector
holdout every live rule makes its update from the same rollout and the one applied is chosen on
a held-out part of it (`HeldOutComparison`). Not needed to read the algorithm: the script's
`agent_classes` builds these in place of independent PPOBaseAgents."""

from __future__ import annotations

import contextlib
import copy
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch
import torch.optim as optim

from command_line import fail, one_line
from ppo_fast import NumpyPPOLearner
from ppo_mujoco_modsel import Args, PPOBaseAgent
from selection_loop import AgentFailure, SharedLearning, check_finite_arrays


# --------------------------------------------------------------------------------------
# --shared-policy: one policy, the update rule selected


# what one shared policy fixes for all its update rules: the buffer, the network, the env's reward filter
SHARED_POLICY_FIXED = ("num_steps", "hidden_size", "activation", "ortho_init", "log_std_init", "gamma")


def check_holdout_args(args: Args) -> None:
    """--selector holdout's own flags: refused where they would change nothing, or out of range."""
    given = [flag for flag, changed in (("--holdout-share", args.holdout_share != Args.holdout_share),
                                        ("--holdout-max-kl", args.holdout_max_kl != Args.holdout_max_kl),
                                        ("--holdout-window", args.holdout_window != Args.holdout_window),
                                        ("--holdout-refit", args.holdout_refit != Args.holdout_refit)) if changed]
    if given and args.selector != "holdout":
        fail(f"{', '.join(given)} shape{'s' if len(given) == 1 else ''} --selector holdout, which is not the selector "
             f"here; add --selector holdout, or drop {', '.join(given)}")
    if args.selector != "holdout":
        return
    if not 0 < args.holdout_share < 1:
        fail(f"--holdout-share is the share of each rollout held out, in (0, 1); got {args.holdout_share:g}")
    if not args.holdout_max_kl > 0:
        fail(f"--holdout-max-kl must be positive, got {args.holdout_max_kl:g}")
    if args.holdout_window < 1:
        fail(f"--holdout-window counts updates, at least 1; got {args.holdout_window}")
    if args.num_steps < HeldOutComparison.BLOCKS:
        fail(f"--selector holdout holds out whole blocks of 1/{HeldOutComparison.BLOCKS} of a rollout: --num-steps "
             f"must be at least {HeldOutComparison.BLOCKS}, got {args.num_steps}")


def check_shared_policy(args: Args, agents: list) -> None:
    """--shared-policy's refusals, one line each: what cannot differ between rules of one policy."""
    if args.share_rollouts:
        fail("--share-rollouts shares rollouts between independent agents, and the default --shared-policy trains "
             "one policy; add --no-shared-policy")
    for key in SHARED_POLICY_FIXED:
        values = sorted({getattr(agent_args, key) for _, _, agent_args in agents}, key=str)
        if len(values) > 1:
            fail(f"--shared-policy (the default): every candidate trains one policy, so {key} must be the same for "
                 f"all, got {', '.join(map(str, values))}; set it with --{key.replace('_', '-')} instead of in "
                 f"--agents, or add --no-shared-policy for independent agents")


def _learner_snapshot(learner) -> object:
    """A copy of the learner's parameters, to put back when an update diverges."""
    if isinstance(learner, NumpyPPOLearner):
        return learner.theta.copy()
    return copy.deepcopy(learner.net.state_dict())


def _learner_rollback(learner, snapshot) -> None:
    if isinstance(learner, NumpyPPOLearner):
        learner.theta[...] = snapshot  # in place: learner.p holds views of it
    else:
        learner.net.load_state_dict(snapshot)
        learner._sync()


class SharedPolicy(SharedLearning):
    """--shared-policy (run_experiment's `link_agents`): builds the one PPO agent that every
    candidate trains (the env and its normalisation, the network, the rollout buffer and the
    generators, with agent 0's seeds, so that a single candidate gives exactly that candidate's
    solo run) and hands it to each; its checkpoint state is that agent's, saved once."""

    def __init__(self, candidates: list["SharedPolicyCandidate"], is_live):
        super().__init__()
        first = candidates[0]
        self.candidates, self.is_live = candidates, is_live
        self.agent = PPOBaseAgent(0, first.args, first.device, first.video_folder)
        self.comparison: HeldOutComparison | None = None  # --selector holdout
        for candidate in candidates:
            candidate.attach(self.agent)

    def report_choices_to(self, selector) -> None:
        """--selector holdout (model_selectors.HeldOutChoice): every update compares the live
        rules on held-out data, and each decision is reported to `selector`."""
        self.comparison = HeldOutComparison(self, selector)
        for candidate in self.candidates:
            candidate.comparison = self.comparison

    def progress_note(self) -> str:
        return "" if self.comparison is None else self.comparison.progress_note()

    def verdict_note(self) -> str:
        return self.comparison.verdict_note()

    def checkpoint_state(self) -> dict:
        state = {**super().checkpoint_state(), "learner": self.agent.checkpoint_state()}
        if self.comparison is not None:
            state["comparison"] = self.comparison.checkpoint_state()
        return state

    def restore(self, state: dict) -> None:
        super().restore(state)
        self.agent.restore(state["learner"])
        if self.comparison is not None:
            self.comparison.restore(state["comparison"])


class OnSharedAgent:
    """A counter that a candidate reads and writes on the one agent it trains."""

    def __init__(self, name: str):
        self.name = name

    def __get__(self, candidate, owner=None):
        return getattr(candidate.shared_agent, self.name)

    def __set__(self, candidate, value) -> None:
        setattr(candidate.shared_agent, self.name, value)


class SharedPolicyCandidate(PPOBaseAgent):
    """Base agent i under --shared-policy: PPO on the one shared policy, with an update rule of its own.

    The env, the network, the rollout buffer, the generators and their counters are the shared
    agent's (`attach`); candidate i owns what makes a PPO update: its flags (step size, annealing,
    KL rule, epochs, clipping ...), its step size as the KL rule left it and its own Adam moments,
    lent to the network for its update (`updating`). Its round plays whole episodes until the
    rollout buffer is full, where candidate i makes the update, then one more whole episode
    (`round_over`): the return of that episode, played by the policy i's update made, is the
    round's return, so the selector (any of them, unchanged) is rewarded by what follows the
    rule it chose. Every transition goes into the policy's updates, whoever is kept: selecting
    costs no samples (HOOF, Paul et al. 2019, selects among step sizes on one policy too, by
    importance sampling instead of a bandit)."""

    # the shared agent's counters; its arrays and objects are the same objects here (`attach`)
    pos, episodes, learned_steps = OnSharedAgent("pos"), OnSharedAgent("episodes"), OnSharedAgent("learned_steps")
    policy_updates = OnSharedAgent("updates")  # all rules' updates: --anneal-lr's progress
    SHARED_OBJECTS = ("env", "env_seed", "obs_dim", "act_dim", "learner", "_hidden", "noise_rng", "shuffle_rng",
                      "obs", "actions", "rewards", "terminated", "truncated", "final_obs", "num_updates_solo")

    def __init__(self, index: int, args: Args, device: torch.device, video_folder: Optional[str] = None):
        self.index, self.args, self.device, self.video_folder = index, args, device, video_folder
        self.lr = args.learning_rate  # the rate it starts from (summary.json's learning_rates)
        self.steps = 0  # the steps of its rounds
        self.updates = 0  # the updates it made to the shared policy
        self.share, self.shared_updates = None, 0  # (--share-rollouts is for independent agents)
        self.shared_agent: PPOBaseAgent | None = None  # the one agent it trains
        self.comparison: HeldOutComparison | None = None
        self._numpy = device.type == "cpu" and args.numpy_update
        self._moments: list | None = None  # its Adam state for the numpy learner: [exp_avg, exp_avg_sq, step]
        self._optimizer: optim.Adam | None = None  # its Adam for the torch learner
        self._rate = args.learning_rate  # its current step size (the KL rule moves it)
        self._updates_at_round_start = self._updates_at_episode_start = 0

    def attach(self, shared_agent: PPOBaseAgent) -> None:
        self.shared_agent = shared_agent
        for name in self.SHARED_OBJECTS:
            setattr(self, name, getattr(shared_agent, name))
        if self._numpy:
            theta = shared_agent.learner.theta
            self._moments = [np.zeros_like(theta), np.zeros_like(theta), 0]
        else:
            self._optimizer = optim.Adam(shared_agent.learner.params, lr=self._rate, eps=1e-5)

    def start_episode(self) -> np.ndarray:
        self._updates_at_episode_start = self.updates
        return super().start_episode()

    def round_over(self) -> bool:
        if self._updates_at_episode_start == self._updates_at_round_start:
            return False  # the episode did not start from this rule's update: play on
        self._updates_at_round_start = self.updates
        return True

    @contextlib.contextmanager
    def updating(self):
        """Lend the network this rule's flags, step size and Adam moments; if the update fails,
        the policy goes on as it was before it and the rollout is dropped."""
        learner = self.learner
        learner.args = self.args
        self.lend_optimizer(learner)
        before = _learner_snapshot(learner)
        try:
            yield
        except AgentFailure:
            _learner_rollback(learner, before)
            self.pos = 0
            raise
        finally:
            self.take_back_optimizer(learner)
        self.policy_updates += 1

    def _log_update(self, stats, clipfracs, values, ret, lr_now, global_step, writer) -> None:
        super()._log_update(stats, clipfracs, values, ret, lr_now, global_step, writer)
        writer.add_scalar("charts/learned_share", self.learned_steps / max(global_step, 1), global_step)

    def lend_optimizer(self, learner) -> None:
        if self._numpy:
            learner.exp_avg, learner.exp_avg_sq, learner.adam_step = self._moments
        else:
            learner.optimizer = self._optimizer
        learner.set_lr(self._rate)

    def take_back_optimizer(self, learner) -> None:
        if self._numpy:
            self._moments = [learner.exp_avg, learner.exp_avg_sq, learner.adam_step]
        self._rate = learner.lr

    def checkpoint_state(self) -> dict:
        adam = ({"exp_avg": self._moments[0].copy(), "exp_avg_sq": self._moments[1].copy(), "step": self._moments[2]}
                if self._numpy else self._optimizer.state_dict())
        return {"steps": self.steps, "updates": self.updates, "rate": self._rate, "adam": adam}

    def restore(self, state: dict) -> None:
        self.steps, self.updates, self._rate = int(state["steps"]), int(state["updates"]), float(state["rate"])
        self._updates_at_round_start = self._updates_at_episode_start = self.updates
        if self._numpy:
            self._moments = [np.array(state["adam"]["exp_avg"], dtype=np.float32),
                             np.array(state["adam"]["exp_avg_sq"], dtype=np.float32), int(state["adam"]["step"])]
        else:
            self._optimizer.load_state_dict(state["adam"])

    def close(self) -> None:
        if self.index == 0:  # the shared env, closed once
            self.env.close()


class HeldOutCandidate(SharedPolicyCandidate):
    """A rule under --selector holdout: every update is the held-out comparison's (every live
    rule's update tried on the same rollout, one applied), and a round is one episode,
    credited to the rule whose update made the policy it starts with."""

    def update(self, next_obs: np.ndarray, global_step: int, writer) -> None:
        self.comparison.update(self.shared_agent, next_obs, global_step, writer)

    def round_over(self) -> bool:
        return True


@dataclass
class RuleTrial:
    """One live rule's update, made from the rollout's training blocks and not yet applied."""

    rule: SharedPolicyCandidate
    parameters: object  # the policy after it (_learner_snapshot)
    optimizer: dict  # the rule's own state after it (its Adam moments, its rate)
    shuffle_state: dict
    stats: dict
    clipfracs: list
    values: np.ndarray
    returns: np.ndarray
    lr_now: float
    gains: np.ndarray  # per held-out block: the mean of (ratio - 1) x advantage
    kl: float  # mean approximate KL from the rollout's policy over the held-out steps


class HeldOutComparison:
    """--selector holdout: the rule of each update chosen on evidence from the rollout itself.

    At every update the rollout is cut into `BLOCKS` contiguous blocks, and a random
    --holdout-share of them is held out. Every live rule makes its own update (its flags, its
    Adam moments, its rate) from the remaining blocks, starting from the same policy with the
    same minibatch order. Each candidate is then scored on the held-out steps by PPO's surrogate
    improvement, the mean of (pi_new / pi_old - 1) x A over them with A the rollout's GAE
    advantages normalised: the first-order estimate of the candidate's gain in return over the
    policy that collected the data (Kakade and Langford's conservative policy iteration; HOOF,
    Paul et al. 2019, chooses among step sizes on one policy from its own data too, by
    weighted importance sampling of whole episodes, which a 1,000-step MuJoCo episode makes
    degenerate). Held-out steps keep an update that fits its own minibatches from winning on
    that fit. A candidate whose held-out KL exceeds --holdout-max-kl is not applied (the
    first-order estimate is only trusted near the old policy); if every one does, the
    smallest step is. The candidate with the largest estimate is applied and the others are
    put back as they were. Its block means give the estimate's standard error, and the choice
    is `separated` when its margin over every other candidate exceeds twice the standard error
    of the paired difference. A rule whose update diverges is retired; the policy goes on.
    Costs: each live rule's update work on (1 - share) of the rollout; no environment step."""

    BLOCKS = 32
    Z = 2.0  # margins beyond Z paired standard errors count as told apart

    def __init__(self, policy: "SharedPolicy", selector):
        args = policy.candidates[0].args
        self.policy, self.selector = policy, selector
        self.share, self.max_kl = args.holdout_share, args.holdout_max_kl
        self.window, self.refit = args.holdout_window, args.holdout_refit
        self.reference_args = args  # the yardstick's advantages use the first candidate's gamma and lambda
        self.held_blocks = min(self.BLOCKS - 2, max(2, round(self.share * self.BLOCKS)))
        seed = np.random.SeedSequence(entropy=args.seed, spawn_key=(len(policy.candidates), 1)).generate_state(1)[0]
        self.rng = np.random.default_rng(int(seed))
        # one entry per update: step, the rule applied, whether it was told apart, and per live rule
        # its estimate, standard error and KL (None for a rule not compared)
        self.decisions: list[dict] = []

    def split(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(training, held-out) step indices of a rollout of `n` steps; the held-out ones come in
        whole blocks, in block order. Steps past the last whole block always train."""
        block = n // self.BLOCKS
        held = np.zeros(n, dtype=bool)
        for k in self.rng.choice(self.BLOCKS, size=self.held_blocks, replace=False):
            held[k * block:(k + 1) * block] = True
        return np.flatnonzero(~held), np.flatnonzero(held)

    def update(self, policy: PPOBaseAgent, next_obs: np.ndarray, global_step: int, writer) -> None:
        net = policy.learner
        check_finite_arrays("actions, observations or rewards in the rollout", [policy.actions, policy.obs, policy.rewards])
        train, held = self.split(len(policy.obs))
        policy.args = net.args = self.reference_args
        try:
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                reference = policy.compute_gae(next_obs)
                gae = {(self.reference_args.gamma, self.reference_args.gae_lambda): reference}
                _, adv, _ = reference
                old_logprobs = net.logprob(policy.obs, policy.actions)
        except ArithmeticError as e:
            policy.pos = 0
            raise AgentFailure(f"floating-point error before update {policy.updates + 1}: {one_line(e)}") from e
        yardstick = ((adv[held] - adv.mean()) / (adv.std() + 1e-8)).astype(np.float64)
        before, shuffle_state = _learner_snapshot(net), policy.shuffle_rng.bit_generator.state
        trials = []
        for rule in self.policy.candidates:
            if self.is_live(rule.index):
                trial = self._try(policy, rule, next_obs, gae, train, held, old_logprobs, yardstick, before,
                                  shuffle_state)
                if trial is not None:
                    trials.append(trial)
        if not trials:
            policy.pos = 0
            raise AgentFailure(f"every live rule's update {policy.updates + 1} failed; the policy is as it was")
        scored = trials
        while True:
            best, separated = self.choose(trials)
            if not self.refit:
                applied, learned = best, len(train)
                break
            # the same rule's update again, from the same start, on every step of the rollout
            everything = np.arange(len(policy.obs))
            refit = self._try(policy, best.rule, next_obs, gae, everything, held[:0], old_logprobs, yardstick,
                              before, shuffle_state)
            if refit is not None:
                applied, learned = refit, len(everything)
                break
            # its refit diverged, so _try retired it: the next best live rule is chosen and refitted
            trials = [t for t in trials if t is not best]
            if not trials:
                policy.pos = 0
                raise AgentFailure(f"every live rule's refit in update {policy.updates + 1} failed; the policy is "
                                   f"as it was")
        self._apply(policy, applied, learned, global_step, writer)
        self._record(best, scored, separated, global_step, writer)

    def is_live(self, rule: int) -> bool:
        return self.policy.is_live(rule) and not self.policy.has_failed(rule)

    def _try(self, policy, rule, next_obs, gae, train, held, old_logprobs, yardstick, before, shuffle_state):
        """Rule `rule`'s update from the training steps, scored on the held-out ones (none: not
        scored), then undone. `gae` holds the rollout's GAE per (gamma, lambda), all from the
        policy before any trial, so each is computed once per update."""
        net = policy.learner
        saved = copy.deepcopy(rule.checkpoint_state())
        policy.args = net.args = rule.args
        policy.index, policy.lr = rule.index, rule.args.learning_rate
        rule.lend_optimizer(net)
        policy.shuffle_rng.bit_generator.state = shuffle_state
        obs, actions = policy.obs, policy.actions
        try:
            lr_now = policy._set_rate()
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                key = (rule.args.gamma, rule.args.gae_lambda)
                if key not in gae:
                    gae[key] = policy.compute_gae(next_obs)
                values, adv, ret = gae[key]
                stats, clipfracs = policy._optimise(obs[train], actions[train], old_logprobs[train], adv[train],
                                                    ret[train], values[train], policy.shuffle_rng,
                                                    desired_kl=rule.args.desired_kl)
                log_ratio = (net.logprob(obs[held], actions[held]) - old_logprobs[held]).astype(np.float64)
            policy._check_update(stats, f"update {policy.updates + 1}")
            gains, kl = np.zeros(0), 0.0
            if len(held):
                ratio = np.exp(log_ratio)
                gains = ((ratio - 1.0) * yardstick).reshape(self.held_blocks, -1).mean(axis=1)
                kl = float(np.mean((ratio - 1.0) - log_ratio))
            if not (np.isfinite(gains).all() and math.isfinite(kl)):
                raise AgentFailure(f"non-finite held-out estimate in update {policy.updates + 1}")
            rule.take_back_optimizer(net)
            return RuleTrial(rule=rule, parameters=_learner_snapshot(net), optimizer=copy.deepcopy(rule.checkpoint_state()),
                             shuffle_state=policy.shuffle_rng.bit_generator.state, stats=stats, clipfracs=clipfracs,
                             values=values, returns=ret, lr_now=lr_now, gains=gains, kl=kl)
        except (ArithmeticError, AgentFailure) as e:
            reason = e.reason if isinstance(e, AgentFailure) else f"floating-point error in update {policy.updates + 1}: {one_line(e)}"
            self.policy.record_failure(rule.index, f"{reason} (held-out comparison; the policy goes on without it)")
            return None
        finally:
            rule.restore(saved)  # only the update applied moves a rule's own state
            _learner_rollback(net, before)

    def choose(self, trials: list[RuleTrial]) -> tuple[RuleTrial, bool]:
        """The trial to apply: among those within the KL bound now (the smallest KL if none is),
        the one whose rule has the largest mean held-out estimate over the last --holdout-window
        updates, this one included (ties go to the lower index); and whether it is separated from
        every other trial within the bound. Every live rule is scored at every update, so the
        window averages each rule's estimates from the same updates."""
        eligible = [t for t in trials if t.kl <= self.max_kl] or [min(trials, key=lambda t: t.kl)]
        if self.window == 1:
            best = max(eligible, key=lambda t: (float(t.gains.mean()), -t.rule.index))
            others = [t for t in eligible if t is not best]
            return best, bool(others) and all(self._margin(best, other) > self.Z for other in others)
        now = {t.rule.index: float(t.gains.mean()) for t in trials}
        past = self.decisions[-(self.window - 1):]

        def history(i: int) -> list:
            return [d["estimate"][i] for d in past] + [now[i]]

        def mean(i: int) -> float:
            values = [v for v in history(i) if v is not None]
            return float(np.mean(values))

        best = max(eligible, key=lambda t: (mean(t.rule.index), -t.rule.index))
        others = [t for t in eligible if t is not best]
        return best, bool(others) and all(self._window_margin(history(best.rule.index), history(o.rule.index)) > self.Z
                                          for o in others)

    @staticmethod
    def _window_margin(best: list, other: list) -> float:
        """The paired difference of two rules' estimates over the updates both were scored in,
        in its standard errors (0 with fewer than two such updates)."""
        diff = np.array([a - b for a, b in zip(best, other) if a is not None and b is not None])
        return HeldOutComparison._in_standard_errors(diff) if len(diff) >= 2 else 0.0

    @staticmethod
    def _margin(best: RuleTrial, other: RuleTrial) -> float:
        """The paired difference of two trials' held-out gains, in its standard errors."""
        return HeldOutComparison._in_standard_errors(best.gains - other.gains)

    @staticmethod
    def _in_standard_errors(diff: np.ndarray) -> float:
        """The mean of paired differences over its standard error (inf for a positive mean with
        no spread)."""
        se = _stderr(diff)
        return float(diff.mean()) / se if se > 0 else (math.inf if diff.mean() > 0 else 0.0)

    def _apply(self, policy, best: RuleTrial, learned: int, global_step: int, writer) -> None:
        net, rule = policy.learner, best.rule
        _learner_rollback(net, best.parameters)
        rule.restore(best.optimizer)
        rule.lend_optimizer(net)  # the learner holds the applied rule's moments, as after a plain update
        policy.args = net.args = rule.args
        policy.index, policy.lr = rule.index, rule.args.learning_rate
        policy.shuffle_rng.bit_generator.state = best.shuffle_state
        rule.updates += 1
        policy.updates += 1
        policy.learned_steps += learned
        policy.pos = 0
        rule._log_update(best.stats, best.clipfracs, best.values, best.returns, best.lr_now, global_step, writer)

    def _record(self, best: RuleTrial, trials: list[RuleTrial], separated: bool, global_step: int, writer) -> None:
        m = len(self.policy.candidates)
        estimate, stderr, kl = [None] * m, [None] * m, [None] * m
        for t in trials:
            i = t.rule.index
            estimate[i] = float(t.gains.mean())
            stderr[i] = _stderr(t.gains)
            kl[i] = t.kl
            writer.add_scalar(f"rule_choice/{i}/estimate", estimate[i], global_step)
            writer.add_scalar(f"rule_choice/{i}/stderr", stderr[i], global_step)
            writer.add_scalar(f"rule_choice/{i}/kl", kl[i], global_step)
        chosen = best.rule.index
        writer.add_scalar("rule_choice/chosen", chosen, global_step)
        writer.add_scalar("rule_choice/separated", float(separated), global_step)
        self.decisions.append({"step": int(global_step), "chosen": chosen, "separated": separated,
                               "estimate": estimate, "stderr": stderr, "kl": kl})
        self.selector.choose(chosen)

    def progress_note(self) -> str:
        if not self.decisions:
            return ""
        last = self.decisions[-1]
        i = last["chosen"]
        how = "told apart" if last["separated"] else "not told apart"
        return (f"rule {i} applied: held-out gain {last['estimate'][i]:+.3f} ± {last['stderr'][i]:.3f}, "
                f"KL {last['kl'][i]:.3f}, {how} | ")

    def verdict_note(self) -> str:
        """What the end-of-run verdict says of the decisions: how often one was told apart."""
        if not self.decisions:
            return "no held-out comparison was made (no rollout was filled)"
        told = sum(d["separated"] for d in self.decisions)
        last_half = [d["chosen"] for d in self.decisions[len(self.decisions) // 2:]]
        shares = np.bincount(last_half, minlength=len(self.policy.candidates)) / len(last_half)
        return (f"the held-out comparisons told the applied rule apart from the others in {told} of "
                f"{len(self.decisions)} updates; rules applied over the last half: "
                + ", ".join(f"{i} {share:.0%}" for i, share in enumerate(shares)))

    def summary(self) -> dict:
        """summary.json's `rule_choice`: how often each rule was applied, per quarter of the
        updates, how often the choice was told apart, and every decision."""
        m = len(self.policy.candidates)
        chosen = np.array([d["chosen"] for d in self.decisions], dtype=np.int64)
        quarters = [part for part in np.array_split(chosen, 4)]
        return {
            "held_out_share": self.held_blocks / self.BLOCKS, "max_kl": self.max_kl, "window": self.window,
            "refit": self.refit,
            "updates": len(chosen),
            "applied": np.bincount(chosen, minlength=m).tolist(),
            "applied_share_by_quarter": [(np.bincount(q, minlength=m) / max(len(q), 1)).tolist() for q in quarters],
            "separated_share": float(np.mean([d["separated"] for d in self.decisions])) if self.decisions else None,
            "decisions": self.decisions,
        }

    def checkpoint_state(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "decisions": copy.deepcopy(self.decisions)}

    def restore(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.decisions = copy.deepcopy(state["decisions"])


def _stderr(values: np.ndarray) -> float:
    """The standard error of the mean of `values` (its sample standard deviation over √n)."""
    return float(values.std(ddof=1)) / math.sqrt(len(values))
