"""The selection loop both experiment scripts run (arXiv 2512.02214, Algorithm 2).

- `BaseAgent`: what a base agent is (docs/your_agent.md); `AgentFailure`, what it raises when
  it cannot go on (an env that raises, through `env_call`; a non-finite return, loss or
  parameter; a floating-point error in its update): the loop retires it and goes on;
  `SharedLearning`, what connects agents that learn from each other's data;
- `SelectionLoop`: the loop itself: the selector picks an agent, it plays one whole episode and
  learns from it, and the episode's normalised return updates the selector;
- `start_run` and `SelectionRun`: one run of a script around the loop (set-up, --resume,
  checkpoints, preemption, the end), as each script's `main` uses them; `run_experiment` is the
  same for a learner of your own. When no agent is left, the run ends with `NO_AGENT_LEFT_EXIT`
  after writing its summary.
"""

from __future__ import annotations

import math
import os
import shutil
import time
import typing
from dataclasses import dataclass

import numpy as np

import checkpoints
import run_logging
from checkpoints import RESUMABLE_EXIT
from command_line import (NO_AGENT_LEFT_EXIT, ConfigurationError, NoAgentLeft, RunStopped, SelectionArgs, fail,
                          one_line, selector_from_args)
from model_selectors import HeldOutChoice, ReturnNormalizer, Selector, observe_return


@typing.runtime_checkable
class BaseAgent(typing.Protocol):
    """What `run_experiment` needs of a base agent (the scripts' PPOBaseAgent, DQNBaseAgent,
    SharedPolicyCandidate; docs/your_agent.md builds one). Checked when the run is set up."""

    steps: int
    """the environment steps this agent has taken (its share of the budget)"""

    def play_round(self, global_step: int, max_steps: int, writer, tick) -> tuple[bool, float, int, int]:
        """Play one whole episode from a fresh reset, learning as it goes, in at most `max_steps`
        steps; call `tick(step)` now and then. Returns (finished, raw return, length, steps
        taken); raise AgentFailure when the agent cannot go on."""

    def state_dict(self) -> dict:
        """What --save-model keeps: tensors and plain data (the script's policy class plays it)."""

    def checkpoint_state(self) -> dict:
        """Everything needed to go on exactly, between two episodes (arrays, tensors, plain data)."""

    def restore(self, state: dict) -> None:
        """Take up a state that `checkpoint_state` gave, on a freshly built agent."""

    def close(self) -> None:
        """Close the agent's envs."""


BASE_AGENT_METHODS = tuple(name for name, member in vars(BaseAgent).items()
                           if callable(member) and not name.startswith("_"))  # the Protocol's methods


class AgentFailure(Exception):
    """A base agent cannot go on: raised from inside its episode with the reason, in words.
    `steps_taken` (set by the caller) counts the steps its unfinished episode used."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason
        self.steps_taken = 0


class SharedLearning:
    """What connects base agents that learn from each other's data (run_experiment's
    `link_agents`; the scripts' SharedReplay and SharedRollouts): it keeps the agents that
    failed while another one played, for the loop to retire after the round, and saves them
    in the checkpoint."""

    def __init__(self):
        self._failed: dict[int, str] = {}
        self._reported: set[int] = set()

    def record_failure(self, agent: int, reason: str) -> None:
        self._failed[agent] = reason

    def has_failed(self, agent: int) -> bool:
        return agent in self._failed

    def failures(self) -> list[tuple[int, str]]:
        """The failures not reported yet, [(agent, reason)]."""
        new = [(j, reason) for j, reason in self._failed.items() if j not in self._reported]
        self._reported.update(j for j, _ in new)
        return new

    def checkpoint_state(self) -> dict:
        return {"failed": dict(self._failed)}

    def restore(self, state: dict) -> None:
        self._failed = {int(j): reason for j, reason in state["failed"].items()}
        self._reported = set(self._failed)


def env_call(method, *args, **kwargs):
    """`method(*args, **kwargs)`, a call of an agent's env (its reset or step): whatever the env
    raises, this agent cannot go on, and is retired (AgentFailure) while the run goes on."""
    try:
        return method(*args, **kwargs)
    except Exception as e:  # noqa: BLE001 - whatever the env raises
        raise AgentFailure(f"its env raised on {method.__name__}: {type(e).__name__}: {one_line(e)}") from e


def check_finite_arrays(what: str, arrays) -> None:
    """Raise AgentFailure naming `what` if any of the numpy arrays or torch tensors holds NaN/inf."""
    for k, a in enumerate(arrays):
        if hasattr(a, "detach"):
            import torch

            ok = bool(torch.isfinite(a.detach()).all())
        else:
            ok = bool(np.isfinite(a).all())
        if not ok:
            raise AgentFailure(f"non-finite {what} (tensor {k})")


def seed_and_device(args: SelectionArgs):
    """CleanRL's global seeding and device choice: python, numpy and torch seeded with --seed
    (each agent also seeds its own generators from (seed, index)), --torch-threads, and CUDA
    when asked for and present, else the CPU."""
    import random

    import torch

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    if hasattr(args, "torch_threads"):  # a numpy learner's script has no such flag
        torch.set_num_threads(args.torch_threads)
    return torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")


class SelectionLoop:
    """The paper's Algorithm 2 over one step budget, the bookkeeping of its rounds.

        loop = SelectionLoop(selector, normalizer, logger, total_timesteps)
        for i in loop.rounds():                    # the selector picks agent i
            try:
                outcome = play(i)                  # one whole episode: (finished, return, length, steps)
            except AgentFailure as failure:
                outcome = failure
            loop.end_round(i, outcome)             # the selector is updated with the normalised return

    An episode cut short by the budget ends the loop and is not reported. An agent whose
    episode raises `AgentFailure`, or returns a NaN/inf return, is retired (`selector.retire`,
    logged): its partial episode is not reported, its steps stay counted (`steps_of(i)` before
    and after, or else the failure's `steps_taken`). The loop also ends when the selector has
    no agent left to play. `after_round(global_step, agent_seconds)` runs at every round boundary
    (checkpoints); a resumed run starts at `start_step` with the `agent_seconds` it had. With
    agents that learn from each other's data, an agent may fail while another one plays:
    `side_failures()` gives those [(agent, reason)] after each round, and they are retired the
    same way. `before_round(i)` runs once agent i is picked, before its episode."""

    def __init__(self, selector: Selector, normalizer: ReturnNormalizer, logger, total_timesteps: int, *,
                 start_step: int = 0, agent_seconds: list[float] | None = None, after_round=None,
                 side_failures=None, before_round=None, steps_of=None):
        self.selector, self.normalizer, self.logger, self.total_timesteps = selector, normalizer, logger, total_timesteps
        self.global_step = start_step
        self.agent_seconds = [0.0] * logger.num_agents if agent_seconds is None else list(agent_seconds)
        self.after_round, self.side_failures, self.before_round = after_round, side_failures, before_round
        self.steps_of = steps_of
        self._range_warned = self._cut = False
        self._started = self._steps_before = 0.0

    @property
    def steps_left(self) -> int:
        return self.total_timesteps - self.global_step

    def rounds(self):
        """The agent of each round, until the budget is spent, an episode is cut short by it, or
        no agent is left."""
        selector = self.selector
        while self.global_step < self.total_timesteps and selector.available().any() and not self._cut:
            selector.set_progress(self.global_step / self.total_timesteps)
            i = selector.sample()
            self._started = time.perf_counter()
            if self.before_round is not None:
                self.before_round(i)
            self._steps_before = self.steps_of(i) if self.steps_of is not None else 0
            yield i
        self.logger.tick(self.global_step)
        self.logger.writer.add_scalar("charts/SPS", self.logger.sps(self.global_step), self.global_step)

    def end_round(self, i: int, outcome) -> None:
        """Agent i's round is over: `outcome` is what its episode returned (finished, return,
        length, steps taken) or the AgentFailure it raised."""
        selector, logger = self.selector, self.logger
        self.agent_seconds[i] += time.perf_counter() - self._started
        if not isinstance(outcome, AgentFailure) and outcome[0] and not math.isfinite(outcome[1]):
            failure = AgentFailure(f"non-finite episodic return ({outcome[1]})")
            failure.steps_taken, outcome = outcome[3], failure
        if isinstance(outcome, AgentFailure):
            self.global_step += (self.steps_of(i) - self._steps_before if self.steps_of is not None
                                 else outcome.steps_taken)
            selector.retire(i)
            logger.log_retired(self.global_step, i, outcome.reason)
            self._retire_side_failures()
            self._after_round()
            return
        finished, ep_return, ep_len, taken = outcome
        self.global_step += taken
        self._retire_side_failures()
        if not finished:
            self._cut = True
            return
        try:
            r = observe_return(selector, self.normalizer, i, ep_return)
        except ValueError as e:
            logger.writer.close()
            fail(one_line(e))
        normalizer = self.normalizer
        if normalizer.fixed and not self._range_warned and not normalizer.low <= ep_return <= normalizer.high:
            self._range_warned = True  # once: the point is the range, not each episode
            logger.warn(f"--return-range {normalizer.low:g} {normalizer.high:g}: agent {i}'s episodic return "
                        f"{ep_return:,.4g} (step {self.global_step:,}) is outside it, so the selector sees it as "
                        f"{r:g}, like every return beyond that end; widen the range, or leave it out to adapt it")
        logger.log_round(self.global_step, i, ep_return, ep_len, r)
        self._after_round()

    def _retire_side_failures(self) -> None:
        # before any checkpoint of this round: a resumed run must not play them again
        for j, reason in self.side_failures() if self.side_failures is not None else ():
            if not self.selector.retired[j]:
                self.selector.retire(j)
                self.logger.log_retired(self.global_step, j, reason)

    def _after_round(self) -> None:
        if self.after_round is not None and self.global_step < self.total_timesteps:
            self.after_round(self.global_step, self.agent_seconds)


def run_selection(selector: Selector, normalizer: ReturnNormalizer, logger, total_timesteps: int,
                  play, **loop_options) -> tuple[int, list[float]]:
    """`SelectionLoop` with `play(i, global_step, steps_left)` playing agent i's episode; returns
    (global step reached, seconds spent inside each agent's episodes)."""
    loop = SelectionLoop(selector, normalizer, logger, total_timesteps, **loop_options)
    for i in loop.rounds():
        try:
            outcome = play(i, loop.global_step, loop.steps_left)
        except AgentFailure as failure:
            outcome = failure
        loop.end_round(i, outcome)
    return loop.global_step, loop.agent_seconds


@dataclass
class ExperimentRun:
    """One start of a script's run, as `set_up_run` builds it: what the loop and the end of the
    run share."""

    args: SelectionArgs
    script: str
    selector: Selector
    normalizer: ReturnNormalizer
    preemption: typing.Any  # checkpoints.Preemption
    run_dir: str
    writer: typing.Any
    args_dict: dict
    labels: list[str]
    device: typing.Any
    agents: list
    logger: typing.Any  # run_logging.RoundLogger
    sharing: typing.Any  # what link_agents returned, or None
    live: np.ndarray  # the agents neither retired nor dropped, as of the round being played
    agent_specs: list  # base_agents' (label, overrides, args) of each agent


def start_run(args: SelectionArgs, agent_specs: list, episode_steps: int | None, make_agent, script: str,
              link_agents=None, *, saved_policy=None) -> SelectionRun:
    """One start of a script's run, ready for its rounds: selector and normaliser, run folder,
    seeding, the agents; with --resume, everything restored from the run's checkpoint.

    `make_agent(i, agent_args, device, video_folder)` builds base agent i, a `BaseAgent`.
    docs/your_agent.md states this protocol in full. Raises ConfigurationError on bad input.

    `link_agents(agents, is_live)`, where agents learn from each other's data, returns the object
    that connects them (or None): its `checkpoint_state()` / `restore(state)` keep what the agents
    share (saved once, not per agent), and its `failures()` gives [(agent, reason)] for agents
    that failed while another one played; `is_live(j)` says whether agent j is still in play
    (neither retired nor dropped by the selector, `Selector.dropped`) in the round being played.

    `saved_policy(payload, source)` plays one agent from what --save-model writes for it, as the
    script evaluates a saved agent (its PPOPolicy or DQNPolicy); --eval-episodes plays the
    recommended agent with it, and is refused without it.
    """
    if args.eval_episodes > 0 and saved_policy is None:
        fail(f"--eval-episodes: {script} cannot play a saved agent; leave the flag out")
    run, resumed = set_up_run(args, agent_specs, episode_steps, make_agent, script, link_agents)
    start_step, agent_seconds = (0, None) if resumed is None else resume_run(run, resumed)
    return SelectionRun(run, start_step, agent_seconds, saved_policy)


def run_experiment(args: SelectionArgs, agent_specs: list, episode_steps: int | None, make_agent,
                   summary_extra, script: str, link_agents=None, *, saved_policy=None) -> dict:
    """One whole run around base agents of your own (`start_run`'s arguments), the loop of the
    scripts' `main`; returns the summary. `summary_extra(agents, device)` (or None) gives the
    script's own summary.json entries. Raises ConfigurationError on bad input, NoAgentLeft when
    every agent failed and RunStopped on a preemption signal."""
    with start_run(args, agent_specs, episode_steps, make_agent, script, link_agents,
                   saved_policy=saved_policy) as run:
        for i in run.rounds():
            try:
                run.end_round(i, run.agents[i].play_round(run.global_step, run.steps_left, run.writer, run.tick))
            except AgentFailure as failure:
                run.end_round(i, failure)
    return run.finish(summary_extra(run.agents, run.run.device) if summary_extra is not None else None)


def set_up_run(args: SelectionArgs, agent_specs: list, episode_steps: int | None, make_agent, script: str,
               link_agents) -> tuple[ExperimentRun, dict | None]:
    """The selector and normaliser, the run folder and its writer, the seeds, the agents and the
    logger; with --resume, built from the run's checkpoint, which is returned for `resume_run`
    (None without --resume)."""
    import gymnasium as gym

    from run_logging import RoundLogger, open_run

    selector, normalizer, horizon = selector_from_args(args, len(agent_specs), episode_steps)
    # From here on a signal is only noted: loading a checkpoint and building the agents can take
    # minutes, and the run stops cleanly once they are done.
    preemption = checkpoints.Preemption(args.preempt_grace)
    resumed = extended = None
    if args.resume is not None:
        path = os.path.join(args.resume, checkpoints.CHECKPOINT_NAME)
        try:
            resumed, _ = checkpoints.load_checkpoint(path)
        except checkpoints.CheckpointError as e:
            fail(f"--resume: {e}{checkpoints.previous_hint(args.resume)}; nothing was changed")
        from run_logging import DamagedLog, check_rounds_log

        try:
            check_rounds_log(args.resume, resumed["logger"]["rounds"])
        except DamagedLog as e:
            fail(f"--resume: {e}, so the run's log is not the one its checkpoint describes; nothing was changed. "
                 f"The rounds it lacks cannot be rebuilt: start the run again under a new --run-name")
        extended = checkpoints.set_finished_run_aside(args.resume)
    labels = [label for label, _, _ in agent_specs]
    run_dir, writer, args_dict = open_run(args, horizon, resume_step=None if resumed is None else resumed["global_step"],
                                          agent_labels=labels)
    device = seed_and_device(args)
    agents = []
    for i, (_, _, agent_args) in enumerate(agent_specs):
        video = os.path.join(run_dir, "videos", f"agent_{i}") if args.capture_video else None
        try:
            agents.append(make_agent(i, agent_args, device, video))
        except gym.error.DependencyNotInstalled as e:
            fail(one_line(e))
    logger = RoundLogger.for_run(writer, selector, args, labels, resumed=None if resumed is None else resumed["logger"])
    if extended is not None:
        logger.warn(f"the finished run goes on to --total-timesteps {args.total_timesteps:,} from its last checkpoint "
                    f"(round {resumed['logger']['rounds']}, step {resumed['global_step']:,}); its files are kept in "
                    f"{extended}. Up to that step the selector's schedule and any schedule set by the budget "
                    f"(--anneal-lr, DQN's epsilon) followed the old budget; a run whose choices do not depend on the "
                    f"budget (round_robin, fixed) is then exactly the run the new budget would have made")
    # an agent the selector has dropped for good is not trained on the others' data: it would
    # learn for nothing, as the selector samples it again only if every kept agent fails. The
    # selector changes whom it keeps only between rounds, so `play_run` sets this mask before
    # each round and the agents' per-step checks only read it.
    live = selector.in_play()
    sharing = link_agents(agents, live.__getitem__) if link_agents is not None else None
    if isinstance(selector, HeldOutChoice):  # the scripts refuse it where nothing compares the updates
        sharing.report_choices_to(selector)
        logger.progress_note, logger.verdict_note = sharing.progress_note, sharing.verdict_note
    try:
        for i, agent in enumerate(agents):
            missing = [name for name in BASE_AGENT_METHODS if not callable(getattr(agent, name, None))]
            if missing or not hasattr(agent, "steps"):
                fail(f"agent {i} ({labels[i]}) is not a base agent: it lacks {', '.join(missing or ['steps'])} "
                     f"(selection_loop.BaseAgent says what a base agent has)")
        if resumed is None:
            checkpoints.check_round_trip(agents, labels, sharing, fail)
    except ConfigurationError:
        writer.close()
        for agent in agents:
            try:
                agent.close()
            except Exception:  # noqa: BLE001 - the refusal is what matters
                pass
        if resumed is None:  # the folder this start made holds nothing yet
            shutil.rmtree(run_dir, ignore_errors=True)
        raise
    if all(hasattr(agent, "learned_steps") for agent in agents):
        logger.learned_steps = lambda: [agent.learned_steps for agent in agents]
    run = ExperimentRun(args=args, script=script, selector=selector, normalizer=normalizer, preemption=preemption,
                        run_dir=run_dir, writer=writer, args_dict=args_dict, labels=labels, device=device,
                        agents=agents, logger=logger, sharing=sharing, live=live, agent_specs=agent_specs)
    return run, resumed


def resume_run(run: ExperimentRun, resumed: dict) -> tuple[int, list[float]]:
    """Put the selector, normaliser, agents, what they share and the global RNGs back as the
    checkpoint `resumed` has them; returns the step and the agents' seconds to go on from."""
    run.selector.load_state_dict(resumed["selector"])
    if run.sharing is not None:
        run.sharing.restore(resumed["sharing"])
    run.normalizer.load_state_dict(resumed["normalizer"])
    for agent, state in zip(run.agents, resumed["agents"]):
        if state is not None:  # None: retired with a broken env, its state could not be kept
            agent.restore(state)
    checkpoints.set_global_rng_state(resumed["rng"])
    start_step = resumed["global_step"]
    run.logger.note(f"resumed from {checkpoints.CHECKPOINT_NAME}: round {run.logger.rounds}, step {start_step:,}")
    return start_step, resumed["agent_seconds"]


class SelectionRun:
    """One start of a script's run, as each script's `main` (and `run_experiment`) drives it,
    Algorithm 2 in a few lines: `with start_run(...) as run`, then for each agent i that
    `run.rounds()` picks, i's `play_round` and `run.end_round(i, outcome)`, its outcome being
    what the episode returned or the AgentFailure it raised; then `run.finish(extra)`.

    Behind `end_round`: the selector's update, retirement, a checkpoint every --checkpoint-every
    seconds and a clean stop (exit status checkpoints.RESUMABLE_EXIT) on a preemption signal, at
    a round boundary; `tick` is the agents' per-step check (progress, preemption). Leaving the
    `with` block with an episode dropped by --preempt-grace stops the run the same way."""

    def __init__(self, run: ExperimentRun, start_step: int, agent_seconds: list[float] | None, saved_policy):
        self.run, self.saved_policy = run, saved_policy
        self.agents, self.writer = run.agents, run.writer
        self._last_checkpoint = time.monotonic()
        # --keep-checkpoint: a checkpoint at each round boundary once the budget left is under twice the
        # longest round so far, so that the one kept is at the start of the round the budget cut short
        self._last_boundary, self._longest_round = start_step, 0
        try:
            self._signal_at_step = checkpoints.SignalAtStep.from_environment()
        except checkpoints.CheckpointError as e:
            fail(str(e))
        self.loop = SelectionLoop(run.selector, run.normalizer, run.logger, run.args.total_timesteps,
                                  start_step=start_step, agent_seconds=agent_seconds, after_round=self._after_round,
                                  side_failures=None if run.sharing is None else run.sharing.failures,
                                  before_round=self._before_round, steps_of=lambda i: run.agents[i].steps)

    def __enter__(self) -> "SelectionRun":
        if self.run.preemption.requested:
            self.stop(f"stopped by {self.run.preemption.signal_name} before the first round of this start; "
                      f"{'the checkpoint is as it was' if self.run.args.resume is not None else 'no checkpoint was written'}")
        return self

    def __exit__(self, kind, error, traceback) -> bool:
        run = self.run
        if isinstance(error, checkpoints.EpisodeDropped):
            last = os.path.join(run.run_dir, checkpoints.CHECKPOINT_NAME)
            kept = (f"the last checkpoint ({checkpoints.describe_checkpoint(last)}) stays" if os.path.exists(last)
                    else "no checkpoint was written yet, so a resumption starts the run again")
            self.stop(f"stopped by {run.preemption.signal_name}: the episode in progress did not end within "
                      f"--preempt-grace {run.args.preempt_grace:g} s and was dropped; {kept}")
        if error is None:
            run.preemption.restore()
        return False

    @property
    def global_step(self) -> int:
        return self.loop.global_step

    @property
    def steps_left(self) -> int:
        return self.loop.steps_left

    def rounds(self):
        return self.loop.rounds()

    def end_round(self, i: int, outcome) -> None:
        self.loop.end_round(i, outcome)

    def tick(self, step: int) -> None:
        """Called by the agents as they play (every step or every few): progress, preemption."""
        self.run.logger.tick(step)
        self._signal_at_step.check(step)
        self.run.preemption.check()

    def finish(self, extra: dict | None = None) -> dict:
        """--save-model, --eval-episodes, summary.json with the script's own entries `extra`
        (`finish_run`); returns the summary."""
        return finish_run(self.run, extra, self.saved_policy, self.loop.agent_seconds)

    def _before_round(self, i: int) -> None:
        self._signal_at_step.check(self.loop.global_step)
        self.run.live[:] = self.run.selector.in_play()

    def _after_round(self, global_step: int, agent_seconds: list[float]) -> None:
        args, preemption = self.run.args, self.run.preemption
        self._longest_round = max(self._longest_round, global_step - self._last_boundary)
        self._last_boundary = global_step
        near_end = args.keep_checkpoint and args.total_timesteps - global_step < 2 * self._longest_round
        due = near_end or (args.checkpoint_every > 0 and
                           time.monotonic() - self._last_checkpoint >= args.checkpoint_every)
        written = (due or preemption.requested) and self._write_checkpoint(global_step, agent_seconds)
        if preemption.requested:
            self.stop(f"stopped by {preemption.signal_name} after round {self.run.logger.rounds} (step "
                      f"{global_step:,}); {'checkpoint written' if written else 'no new checkpoint could be written'}")

    def _write_checkpoint(self, global_step: int, agent_seconds: list[float]) -> bool:
        run = self.run
        args, selector, logger = run.args, run.selector, run.logger
        state = {"global_step": global_step, "agent_seconds": list(agent_seconds), "selector": selector.state_dict(),
                 "normalizer": run.normalizer.state_dict(), "logger": logger.state_dict(),
                 "agents": [_retired_state(a) if selector.retired[k] else a.checkpoint_state()
                            for k, a in enumerate(run.agents)],
                 "rng": checkpoints.global_rng_state()}
        if run.sharing is not None:
            state["sharing"] = run.sharing.checkpoint_state()
        meta = {"script": run.script, "args": run.args_dict, "round": logger.rounds, "global_step": global_step,
                "commit": checkpoints.git_commit(), "written_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
        self._last_checkpoint = time.monotonic()  # a failed write is tried again one interval later
        try:
            logger.sync()
            size, seconds = checkpoints.save_checkpoint(run.run_dir, state, meta)
        except OSError as e:
            kept = ("the previous checkpoint stays" if os.path.exists(os.path.join(run.run_dir, checkpoints.CHECKPOINT_NAME))
                    else "there is no earlier checkpoint")
            logger.warn(f"checkpoint at step {global_step:,} could not be written ({one_line(e)}); {kept}, "
                        f"and the run goes on (next try in {args.checkpoint_every:g} s)")
            return False
        logger.note(f"checkpoint: round {logger.rounds}, step {global_step:,}, {size / 1e6:.1f} MB in {seconds:.2f} s "
                    f"({size / 1e6 / max(seconds, 1e-9):.0f} MB/s)", seconds=seconds)
        self._last_checkpoint = time.monotonic()
        return True

    def stop(self, message: str) -> None:
        """End this start cleanly: the writer and the log closed, RunStopped raised (exit 75)."""
        run = self.run
        run.logger.note(message)
        run.writer.close()
        run_logging.finish_tracking(run.args, None, exit_code=checkpoints.RESUMABLE_EXIT)
        run.logger.close_rounds()
        if os.path.exists(os.path.join(run.run_dir, checkpoints.CHECKPOINT_NAME)):
            message += f"; continue with --resume {run.run_dir}"
        raise RunStopped(f"{message} (exit status {RESUMABLE_EXIT})")


def _retired_state(agent):
    # A retired agent never plays again, but its counters still go into summary.json; its
    # env may be what broke, and then there is nothing to keep.
    try:
        return agent.checkpoint_state()
    except Exception:  # noqa: BLE001
        return None


def finish_run(run: ExperimentRun, script_extra: dict | None, saved_policy, agent_seconds: list[float]) -> dict:
    """The end of a run: --save-model, --eval-episodes, summary.json, the envs closed and the
    checkpoints removed; exits with NO_AGENT_LEFT_EXIT when every agent failed. Returns the summary."""
    from run_logging import eval_seed, evaluate, save_agents

    args, selector, logger, agents, labels = run.args, run.selector, run.logger, run.agents, run.labels
    if args.save_model:
        save_agents(run.run_dir, run.args_dict, agents, selector, labels, args.exp_name, run.script)
    extra = {"env_id": args.env_id, "agent_overrides": [overrides for _, overrides, _ in run.agent_specs],
             "device": str(run.device), **(script_extra or {})}
    best = selector.recommend()
    if logger.learned_steps is not None:
        # the exploration tax, or its absence: how much of the budget trained the agent kept
        learned = logger.learned_steps()
        extra["agent_learned_steps"] = learned
        global_step = sum(a.steps for a in agents)
        share = learned[best] / max(global_step, 1) if best >= 0 else None
        extra["kept_agent_learned_share"] = share
        if share is not None:
            run.writer.add_scalar("charts/kept_agent_learned_share", share, global_step)
    if args.eval_episodes > 0 and best >= 0:
        policy = saved_policy({"args": run.args_dict, "label": labels[best], "script": run.script,
                               **agents[best].state_dict()}, "the run's recommended agent")
        result = evaluate(policy, run.run_dir, args.eval_episodes, eval_seed(args.seed), video=args.capture_video,
                          writer=run.writer)
        extra["eval"] = {k: result[k] for k in ("agent", "label", "episodes", "mean", "std", "seed", "policy")}
        logger.note(f"eval: {result['mean']:.2f} ± {result['std']:.2f} over {result['episodes']} episodes of agent "
                    f"{best} ({labels[best]}), {result['policy']}; eval.json")
    summary = logger.write_summary(run.run_dir, run.args_dict, [a.steps for a in agents],
                                   agent_seconds=agent_seconds, extra=extra)
    for k, a in enumerate(agents):
        try:
            a.close()
        except Exception:  # noqa: BLE001 - a failed agent's env may be broken; the run is over anyway
            if not selector.retired[k]:
                raise
    # The run is complete: its checkpoints are only its past (and can be gigabytes), unless it is
    # to go on to a larger budget (--keep-checkpoint), from the last one.
    for name in (checkpoints.PREVIOUS_NAME,) if args.keep_checkpoint else (checkpoints.CHECKPOINT_NAME,
                                                                           checkpoints.PREVIOUS_NAME):
        if os.path.exists(os.path.join(run.run_dir, name)):
            os.remove(os.path.join(run.run_dir, name))
    logger.finish(summary, run.run_dir)
    run_logging.finish_tracking(args, summary)
    if not selector.available().any():
        reasons = "; ".join(f"agent {r['agent']} ({r['label']}) at step {r['step']:,}: {r['reason']}"
                            for r in summary["retired"])
        raise NoAgentLeft(f"no agent left to play after step {summary['global_step']:,} ({reasons}); summary.json "
                          f"and TensorBoard in {run.run_dir} are complete (exit status {NO_AGENT_LEFT_EXIT})", summary)
    return summary
