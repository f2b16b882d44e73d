"""--share-replay for dqn_atari_modsel.py (the default): one replay memory that every agent's
games fill and every agent samples from, the agents trained side by side, and --shared-target.
Not needed to read the algorithm: the script's `agent_classes` links its DQNBaseAgents with it."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import torch
from torch.utils.tensorboard import SummaryWriter

from dqn_atari_modsel import DQNBaseAgent
from replay_memory import FrameReplayBuffer
from selection_loop import AgentFailure, SharedLearning

# --------------------------------------------------------------------------------------
# --share-replay: one replay memory that every agent samples from


class SharedReplay(SharedLearning):
    """--share-replay: one replay memory for all base agents, as CERL (Khadka et al. 2019) and
    SEARL (Franke et al. 2021) share one memory between the members of a population; the
    paper (arXiv 2512.02214, Discussion) names sharing data between base agents as its future
    work. Agents play whole games one at a time, so their games go into the memory one after
    the other, each from its own reset; every agent samples its minibatches with its own
    generator. Capacity is the run's --buffer-size, counted once.

    Which step count each schedule runs on (`clock`, the steps before the current one):
      - learning starts once the memory holds more than an agent's learning_starts
        transitions, whoever collected them: the wait exists to fill the memory;
      - --train-agents acting: only the playing agent learns, and its train frequency, target
        period and ε run on its own steps, as without sharing. Each gradient step costs what
        it costs without sharing; there are more of them, as learning starts earlier;
      - --train-agents all: every live agent takes its gradient step every train_frequency
        steps of the run, so each has as many gradient steps between target refreshes as a
        solo run of the whole budget; its ε also runs on the run's steps, because its
        greedy policy has learned from all of them (an agent picked late would otherwise
        play almost at random). About M times the gradient work.
      - --shared-target (with all), AdaQN's rule (Vincent et al. 2024): at every target refresh
        the one target all agents regress onto becomes the target network of the live agent
        whose summed TD loss since the last refresh was lowest, the network closest to the
        Bellman target it was chasing. Who plays is still the selector's choice.
    With `all`, the agents' gradient steps of one run step run side by side in `threads`
    threads: each reads the memory and its own (or the shared) target network and writes only
    its own network, so the numbers are those of one thread. Where a shared target is refreshed
    the step runs one agent after the other, in index order, as with one thread.
    An agent that fails while another one plays is retired after the round (`failures`).
    """

    def __init__(self, agents: list[DQNBaseAgent], is_live, buffer_size: int, train_agents: str,
                 shared_target: bool = False, threads: int = 1):
        super().__init__()
        # torch's kernels release the GIL, so the agents' gradient steps overlap on several cores;
        # each learner thread gets its share of --torch-threads, as nested thread teams on the
        # same cores cost more than they give
        self.pool = None
        if threads > 1:
            self.pool = ThreadPoolExecutor(threads, thread_name_prefix="learner")
            torch.set_num_threads(max(1, torch.get_num_threads() // threads))
        first = agents[0]  # its own generator is never drawn from
        self.rb = FrameReplayBuffer(buffer_size, first.frame_shape, stack=first.stack)
        self.agents, self.is_live, self.train_all = agents, is_live, train_agents == "all"
        self.shared_target = shared_target
        self.target_owner = None  # the agent whose target network everyone uses (None: each its own)
        self.target_choices = [0] * len(agents)
        for agent in agents:
            agent.rb, agent.shared = self.rb, self
            if shared_target:
                agent.td_loss_sum = torch.zeros((), device=agent.device)

    def clock(self, agent: DQNBaseAgent) -> int:
        """The count an agent's ε runs on: the run's transitions (all) or its own steps (acting)."""
        return self.rb.head if self.train_all else agent.steps

    def after_step(self, actor: DQNBaseAgent, global_step: int, writer: SummaryWriter) -> None:
        """The learning that one step of `actor` brings (it has just been added to the memory)."""
        run_clock = self.rb.head - 1
        if not self.train_all:
            if run_clock > actor.args.learning_starts:
                actor.learn_step(actor.steps - 1, global_step, writer)
            return
        learners = [a for a in self.agents if run_clock > a.args.learning_starts and
                    (a is actor or (not self.has_failed(a.index) and self.is_live(a.index)))]
        due = [a for a in learners if run_clock % a.args.train_frequency == 0]
        first = self.agents[0].args
        refreshing_shared = self.shared_target and run_clock % first.target_network_frequency == 0
        if self.pool is not None and len(due) > 1 and not refreshing_shared:
            self.train_side_by_side(due, actor, global_step, writer, log=(run_clock % 100 == 0))
            for agent in learners:
                agent.refresh_if_due(run_clock, global_step, writer)
        else:
            for agent in learners:
                try:
                    agent.learn_step(run_clock, global_step, writer)
                except AgentFailure as e:
                    if agent is actor:
                        raise
                    self.record_failure(agent.index, f"while agent {actor.index} played: {e.reason}")
        if (self.shared_target and run_clock > first.learning_starts
                and run_clock % first.target_network_frequency == 0):
            self.choose_target(global_step, writer)

    def train_side_by_side(self, due: list[DQNBaseAgent], actor: DQNBaseAgent, global_step: int,
                           writer: SummaryWriter, log: bool) -> None:
        """One gradient step of each agent in `due`, in the learner threads."""
        running = [(agent, self.pool.submit(agent.gradient_step, global_step, writer, log)) for agent in due]
        actor_failure = None
        for agent, future in running:
            try:
                future.result()
            except AgentFailure as e:
                if agent is actor:
                    actor_failure = e
                else:  # retired after this round; the actor plays on
                    self.record_failure(agent.index, f"while agent {actor.index} played: {e.reason}")
        if actor_failure is not None:
            raise actor_failure

    def choose_target(self, global_step: int, writer: SummaryWriter) -> None:
        """Every agent has just refreshed its own target network: the one with the lowest TD
        loss since the last refresh becomes everyone's target, and the sums start again."""
        candidates = [(float(a.td_loss_sum), a.index) for a in self.agents
                      if self.is_live(a.index) and not self.has_failed(a.index)]
        finite = [(loss, j) for loss, j in candidates if math.isfinite(loss)]
        if finite:
            self.set_target_owner(min(finite)[1])
            self.target_choices[self.target_owner] += 1
            writer.add_scalar("charts/shared_target", self.target_owner, global_step)
        for agent in self.agents:
            agent.td_loss_sum.zero_()

    def set_target_owner(self, owner: int | None) -> None:
        self.target_owner = owner
        for agent in self.agents:
            agent.target_source = agent if owner is None else self.agents[owner]

    def checkpoint_state(self) -> dict:
        state = {"replay": self.rb.state_dict(), **super().checkpoint_state()}
        if self.shared_target:
            state["shared_target"] = {"owner": self.target_owner, "choices": list(self.target_choices),
                                      "td_loss_sums": [float(a.td_loss_sum) for a in self.agents]}
        return state

    def restore(self, state: dict) -> None:
        self.rb.load_state_dict(state["replay"])
        super().restore(state)
        if self.shared_target:
            saved = state["shared_target"]
            self.set_target_owner(saved["owner"])
            self.target_choices = list(saved["choices"])
            for agent, loss in zip(self.agents, saved["td_loss_sums"]):
                agent.td_loss_sum.fill_(loss)
