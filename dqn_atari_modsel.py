# DQN with online model selection on Atari (arXiv 2512.02214's architecture task), CleanRL style.
# Each round the selector picks a base agent, a whole CleanRL dqn_atari learner, and it plays
# one whole game, all lives, and learns as it plays (the loop in `main`, the paper's
# Algorithm 2); the selector sees the game's unclipped score. MinAtar's games (Young & Tian
# 2019, MinAtar/<Game>-v1) run too, on their own networks: 10x10 grids, no preprocessing.
#
# Differences from CleanRL's dqn_atari.py:
#  - M agents on one step budget, one env each, and one replay memory that every agent's games
#    go into and every live agent trains on, every train_frequency steps of the run, so each
#    network learns from the whole budget while the selector picks who plays (after main,
#    below); --no-share-replay gives the paper's independent agents, whose epsilon, learning
#    start, train frequency and target updates run on their own steps, as in a solo run;
#  - the DeepMind preprocessing as CleanRL's, for one gymnasium 1.x env (atari_wrappers.py),
#    from ALE's own grayscale screen; life loss ends a learning episode, not the round;
#  - the replay memory stores each 84x84 frame once, stacks rebuilt at sampling time
#    (replay_memory.py), and a --buffer-size that cannot fit is refused before any agent;
#  - --bf16.
#
#   python dqn_atari_modsel.py --env-id BreakoutNoFrameskip-v4
#   python dqn_atari_modsel.py --env-id MinAtar/Breakout-v1 --total-timesteps 500000
#   python dqn_atari_modsel.py --architectures nature                   # plain DQN
#   python dqn_atari_modsel.py --no-share-replay                        # the paper's independent agents
#   python dqn_atari_modsel.py --architectures nature nature nature --no-share-replay  # self model selection
from __future__ import annotations

import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np

import gymnasium as gym
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.utils.tensorboard import SummaryWriter

from atari_wrappers import EpisodicLife, FireReset, GameStats, MaxAndSkip, NoopReset, WarpFrame
from replay_memory import FrameReplayBuffer, preflight_memory
from command_line import SelectionArgs, exit_on_error, one_line, raising_errors
from dqn_bf16 import bf16_copies, refresh_copy, set_precision
from env_setup import check_game_env, find_wrapper, make_minatar_env, make_with_video, register_atari
import dqn_command_line
from agent_state import DQNAgentState
from q_networks import build_q_layers
from saved_agents import DQNPolicy
from selection_loop import AgentFailure, check_finite_arrays, env_call, start_run

# dqn_shared_replay.py imports this file: run as a script, it is still one module
sys.modules.setdefault("dqn_atari_modsel", sys.modules[__name__])

warnings.filterwarnings("ignore", message=r".*is out of date.*")

register_atari()


@dataclass
class Args(SelectionArgs):
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""

    # the base agents
    architectures: Optional[list[str]] = None
    """the base agents' Q-networks, the paper's task; repeats allowed (None: shallow nature tiny, on MinAtar minatar minatar_deep minatar_tiny)"""
    agents: Optional[list[str]] = None
    """one "key=value,..." entry per base agent, overriding the per-agent flags below (e.g. architecture, gamma)"""

    # algorithm specific arguments (CleanRL dqn_atari defaults)
    env_id: str = "BreakoutNoFrameskip-v4"
    """the id of the environment"""
    total_timesteps: int = 10000000
    """total agent steps of all agents together"""
    architecture: Optional[str] = None
    """each agent's Q-network, where neither --architectures nor --agents sets it (None: nature, on MinAtar minatar)"""
    learning_rate: float = 1e-4
    """the learning rate of the optimizer"""
    buffer_size: Optional[int] = None
    """replay memory capacity in transitions, of the shared memory or of each agent's own with --no-share-replay, allocated as it fills (None: 1000000; on MinAtar 100000)"""
    gamma: float = 0.99
    """the discount factor gamma"""
    tau: float = 1.0
    """the target network update rate"""
    target_network_frequency: int = 1000
    """steps between target network updates: the run's steps with the shared memory and --train-agents all, else the agent's own"""
    batch_size: int = 32
    """the batch size of sample from the replay memory"""
    start_e: float = 1.0
    """the starting epsilon for exploration"""
    end_e: float = 0.01
    """the ending epsilon for exploration"""
    exploration_fraction: float = 0.10
    """the fraction of `total-timesteps` it takes from start-e to go end-e (the run's steps with --train-agents all, else the agent's own)"""
    learning_starts: Optional[int] = None
    """transitions in the agent's memory (the shared one by default) before it starts learning (None: 80000; on MinAtar 5000)"""
    train_frequency: int = 4
    """steps between two gradient steps: the run's steps with --train-agents all, else the agent's own"""
    torch_threads: int = os.cpu_count() or 1
    """torch intra-op threads: all cores by default (the gradient step is compute-bound); 1 when several runs share the machine"""
    share_replay: bool = True
    """one replay memory for all agents (--buffer-size counted once) that every agent's games go into; --no-share-replay: the paper's independent agents, each with its own memory"""
    train_agents: Optional[str] = None
    """with --share-replay, which agents learn: all (every agent the selector can still pick, every train_frequency steps of the run) or acting (the agent that plays, on its own steps) (None: all)"""
    learner_threads: Optional[int] = None
    """with --train-agents all, threads that run the agents' gradient steps side by side, sharing --torch-threads (None: one per core, at most one per agent)"""
    shared_target: bool = False
    """with --train-agents all, AdaQN's rule: every agent regresses onto one target, at each refresh the network with the lowest TD loss since the last"""
    bf16: bool = False
    """run the networks' forward and backward passes in bfloat16 (CPUs with AMX or AVX-512 BF16, CUDA); weights, Adam and the TD loss stay float32"""




# --------------------------------------------------------------------------------------
# Q-network: one of q_networks.py's architectures


class QNetwork(nn.Module):
    """Takes uint8 stacks (B, 4, 84, 84) or MinAtar grids (B, C, 10, 10), scaled here, on the
    model side, or inputs already scaled to the network's dtype."""

    def __init__(self, arch: str, num_actions: int, in_channels: int = 4):
        super().__init__()
        self.arch = arch
        self.network = nn.Sequential(*build_q_layers(arch, num_actions, in_channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dtype == torch.uint8:
            x = scale_frames(x, self.network[0].weight.dtype)
        return self.network(x)


def scale_frames(frames: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """uint8 frames to [0, 1]. In bfloat16 (--bf16) the division runs in bfloat16, which rounds
    every one of the 256 values exactly as float32's x / 255 rounded to bfloat16 does (so as
    autocast does), in one pass over half the bytes."""
    return frames / 255.0 if dtype == torch.float32 else frames.to(dtype).div_(255.0)


# --------------------------------------------------------------------------------------
# environment: the DeepMind wrappers, small, for ONE gymnasium 1.x env


def make_env(env_id: str, seed: int, video_folder: Optional[str] = None, video_every_episode: bool = False,
             **make_kwargs) -> gym.Env:
    """The DeepMind stack for one env (a MinAtar game: make_minatar_env).  Reward clipping happens in the agent (the game score
    must stay unclipped); the 4-frame stack is gymnasium's FrameStackObservation. Videos (one
    per game) follow gymnasium's schedule (games 0, 1, 8, 27, ...) or, for evaluation, every game."""
    if env_id.startswith("MinAtar/"):
        return make_minatar_env(env_id, seed)
    env = make_with_video(env_id, video_folder, video_every_episode, obs_type="grayscale", disable_env_checker=True,
                          **make_kwargs)
    env = GameStats(env)
    env = NoopReset(env, noop_max=30)
    env = MaxAndSkip(env, skip=4)
    env = EpisodicLife(env)
    if "FIRE" in env.unwrapped.get_action_meanings():
        env = FireReset(env)
    env = WarpFrame(env, 84)
    env = gym.wrappers.FrameStackObservation(env, 4)
    env.action_space.seed(seed)
    return env


# --------------------------------------------------------------------------------------
# one DQN base agent: its games (play_round) and its gradient step (the TD target, the loss, Adam)


def linear_schedule(start_e: float, end_e: float, duration: float, t: int) -> float:
    slope = (end_e - start_e) / duration
    return max(slope * t + start_e, end_e)


class DQNBaseAgent(DQNAgentState):
    """CleanRL's DQN learner for one env, driven one whole game at a time."""

    def __init__(self, index: int, args: Args, device: torch.device, num_actions: int,
                 video_folder: Optional[str] = None, frame_shape: tuple[int, ...] = (84, 84)):
        """`args` are this agent's own: the run's flags with its --agents overrides.
        `frame_shape`: Atari's (84, 84) screens, stacked 4 deep, or a MinAtar game's (C, 10, 10)."""
        self.index = index
        self.arch = arch = args.architecture
        self.args = args
        self.device = device
        # All of this agent's randomness comes from (seed, index).
        net_seed, env_seed, explore_seed, replay_seed = np.random.SeedSequence(
            entropy=args.seed, spawn_key=(index,)
        ).generate_state(4)
        self.env_seed = int(env_seed)
        self.env = make_env(args.env_id, self.env_seed, video_folder)
        self.stats_env: GameStats = find_wrapper(self.env, GameStats)
        self.num_actions = num_actions
        self.frame_shape = tuple(frame_shape)
        self.stack = 4 if len(self.frame_shape) == 2 else 1  # MinAtar's grids are observed alone
        in_channels = self.stack if self.stack > 1 else self.frame_shape[0]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(net_seed))
            self.q_network = QNetwork(arch, num_actions, in_channels).to(device)
            self.target_network = QNetwork(arch, num_actions, in_channels).to(device)
        self.target_network.load_state_dict(self.q_network.state_dict())
        # On CPU the learning network runs channels-last (its backward pass is faster there; the
        # target's forward is not) and Adam is the fused kernel: the same update as torch's
        # default per-parameter loop up to float rounding, at a fraction of the cost.
        self.channels_last = device.type == "cpu"
        if self.channels_last:
            self.q_network = self.q_network.to(memory_format=torch.channels_last)
        self.q_bf16, self.target_bf16 = bf16_copies(args, self.q_network, self.target_network, self.channels_last)
        try:
            self.optimizer = torch.optim.Adam(self.q_network.parameters(), lr=args.learning_rate, fused=True)
        except (RuntimeError, TypeError, ValueError):  # pragma: no cover - older torch / odd devices
            self.optimizer = torch.optim.Adam(self.q_network.parameters(), lr=args.learning_rate)
        self.rng = np.random.default_rng(int(explore_seed))
        self.replay_rng = np.random.default_rng(int(replay_seed))  # draws this agent's minibatches
        self.rb = FrameReplayBuffer(args.buffer_size, self.frame_shape, stack=self.stack, rng=self.replay_rng)
        self.shared = None  # dqn_shared_replay.SharedReplay, with --share-replay
        self.target_source = self  # whose target network builds this agent's TD target (--shared-target)
        self.td_loss_sum = None  # --shared-target: this agent's TD loss since the last refresh (a tensor)
        self.eps_duration = args.exploration_fraction * args.total_timesteps  # a solo run's schedule
        self.steps = 0  # this agent's own steps
        self.games = 0  # games started (real resets)
        self.updates = 0
        self.target_updates = 0
        # the transitions its updates have drawn from: the memory's count at its last gradient
        # step (its own steps, or every agent's with --share-replay), for the learned share
        self.learned_steps = 0
        # the wall time of this process's gradient steps (not saved: a resumed run counts its own)
        self.train_seconds, self.timed_updates = 0.0, 0

    def play_round(self, global_step: int, max_steps: int, writer: SummaryWriter, tick) -> tuple[bool, float, int, int]:
        """Play one whole game (all lives) from a real reset, at most `max_steps` steps, learning as it
        plays; returns (finished, unclipped game score, game length, steps taken)."""
        args, env, rb, stats = self.args, self.env, self.rb, self.stats_env
        obs, _ = env_call(env.reset, seed=self.env_seed) if self.games == 0 else env_call(env.reset)
        self.games += 1
        resets = stats.resets
        stacked = self.stack > 1  # the replay memory stores each frame once: the newest of a stack
        rb.start_episode(obs[-1] if stacked else obs)
        q = self.q_network if self.q_bf16 is None else self.q_bf16
        dev, rng, n_act = self.device, self.rng, self.num_actions
        i = self.index
        for t in range(max_steps):
            s = self.steps
            eps = self.epsilon()
            if rng.random() < eps:
                action = int(rng.integers(n_act))
            else:
                with torch.inference_mode():
                    action = int(q(torch.from_numpy(obs).to(dev).unsqueeze(0)).argmax(1).item())
            next_obs, reward, terminated, truncated, _ = env_call(env.step, action)
            rb.add(next_obs[-1] if stacked else next_obs, action, float(np.sign(reward)), terminated, truncated)
            self.steps = s + 1
            if self.shared is not None:
                self.shared.after_step(self, global_step + t + 1, writer)
            elif s > args.learning_starts:
                self.learn_step(s, global_step + t + 1, writer)
            if s % 100 == 0:
                writer.add_scalar(f"agents/{i}/epsilon", eps, global_step + t + 1)
            if (t & 127) == 127:
                tick(global_step + t + 1)
            if terminated or truncated:
                if stats.over:  # the real game over (or ALE's time limit)
                    return self._game_over(t + 1)
                obs, _ = env_call(env.reset)  # soft reset after a lost life: a new learning episode
                if stats.resets != resets or stats.over:  # the game ended inside the soft reset
                    return self._game_over(t + 1)
                rb.start_episode(obs[-1] if stacked else obs)
            else:
                obs = next_obs
        return False, float("nan"), max_steps, max_steps

    def epsilon(self) -> float:
        a = self.args
        clock = self.steps if self.shared is None else self.shared.clock(self)
        return linear_schedule(a.start_e, a.end_e, self.eps_duration, clock)

    def _game_over(self, length: int) -> tuple[bool, float, int, int]:
        # once per game: a diverged network plays on with NaN Q-values (argmax = action 0)
        check_finite_arrays("Q-network parameters at the end of a game", self.q_network.parameters())
        return True, self.stats_env.final_score, length, length

    def learn_step(self, s: int, global_step: int, writer: SummaryWriter) -> None:
        """What step `s` of this agent's learning clock brings, once learning has started: a
        gradient step every train_frequency steps, a target refresh every
        target_network_frequency steps. The clock is its own steps, or the run's with
        --share-replay --train-agents all (SharedReplay.clock)."""
        if s % self.args.train_frequency == 0:
            self.gradient_step(global_step, writer, log=(s % 100 == 0))
        self.refresh_if_due(s, global_step, writer)

    def refresh_if_due(self, s: int, global_step: int, writer: SummaryWriter) -> None:
        if s % self.args.target_network_frequency == 0:
            self.update_target()
            self.target_updates += 1
            writer.add_scalar(f"agents/{self.index}/target_updates", self.target_updates, global_step)

    def gradient_step(self, global_step: int, writer: SummaryWriter, log: bool) -> None:
        started = time.perf_counter()
        args, dev = self.args, self.device
        frames, actions, rewards, dones = self.rb.sample(args.batch_size, self.replay_rng)
        x = torch.from_numpy(frames).to(dev)
        source = self.target_source
        target = source.target_network
        if self.target_bf16 is not None:
            # the frames are scaled once, for both networks
            target, x = source.target_bf16, scale_frames(x, torch.bfloat16)
        obs, next_obs = self.rb.split(x)
        with torch.no_grad():
            target_max = target(next_obs).max(dim=1).values.float()
        td_target = torch.from_numpy(rewards).to(dev) + args.gamma * target_max * (1 - torch.from_numpy(dones).to(dev))
        obs = obs.contiguous(memory_format=torch.channels_last) if self.channels_last else obs
        q_values = (self.q_network if self.q_bf16 is None else self.q_bf16)(obs)
        old_val = q_values.float().gather(1, torch.from_numpy(actions).to(dev).unsqueeze(1)).squeeze(1)
        loss = F.mse_loss(td_target, old_val)
        self.optimizer.zero_grad()
        try:
            loss.backward()
            if self.q_bf16 is not None:
                for weight, weight_bf16 in zip(self.q_network.parameters(), self.q_bf16.parameters()):
                    weight.grad, weight_bf16.grad = weight_bf16.grad.float(), None
            self.optimizer.step()
        except ArithmeticError as e:
            raise AgentFailure(f"floating-point error in gradient step {self.updates + 1}: {one_line(e)}") from e
        if self.q_bf16 is not None:
            refresh_copy(self.q_bf16, self.q_network)
        if self.td_loss_sum is not None:  # summed without reading it: no device sync per step
            self.td_loss_sum += loss.detach()
        self.updates += 1
        self.learned_steps = self.rb.head
        if log:
            # checked where the loss is read anyway (every 100 steps): a NaN spreads to every
            # later loss, so nothing escapes, and no extra device sync is paid
            i, td_loss, q_mean = self.index, loss.item(), old_val.mean().item()
            if not (math.isfinite(td_loss) and math.isfinite(q_mean)):
                raise AgentFailure(f"non-finite loss at gradient step {self.updates}: td_loss {td_loss}, "
                                   f"mean Q {q_mean}")
            writer.add_scalar(f"agents/{i}/losses/td_loss", td_loss, global_step)
            writer.add_scalar(f"agents/{i}/q_values", q_mean, global_step)
        self.train_seconds += time.perf_counter() - started  # with its minibatch draw, as the host sees it
        self.timed_updates += 1

    def update_target(self) -> None:
        tau = self.args.tau
        with torch.no_grad():
            for tp, qp in zip(self.target_network.parameters(), self.q_network.parameters()):
                if tau == 1.0:
                    tp.copy_(qp)
                else:
                    tp.copy_(tau * qp + (1.0 - tau) * tp)
        if self.target_bf16 is not None:
            refresh_copy(self.target_bf16, self.target_network)

    def close(self) -> None:
        self.env.close()


# --------------------------------------------------------------------------------------
# the loop, the paper's Algorithm 2: each round the selector picks an agent, which plays one game


def main(argv: Optional[list[str]] = None) -> dict:
    """A run of DQN base agents under the selector; returns its summary. A typed error
    (command_line's ConfigurationError, NoAgentLeft, RunStopped) is printed as one line and the
    process exits with its status."""
    with exit_on_error():
        args, agent_specs = parse_args(argv)
        precision = set_precision(args)
        num_actions, max_game_steps, frame_shape = check_game_env(args.env_id)  # one clear line on a bad env
        memories = [args.buffer_size] if args.share_replay else [a.buffer_size for _, _, a in agent_specs]
        replay_worst_case = preflight_memory(memories, args.total_timesteps, frame_shape)
        make_agent, link_agents = agent_classes(args, agent_specs, num_actions, frame_shape)
        with start_run(args, agent_specs, max_game_steps, make_agent, SCRIPT, link_agents,
                       saved_policy=DQNPolicy) as run:
            for i in run.rounds():  # the selector picks base agent i
                try:  # i plays one whole game, all its lives, and learns as it plays
                    run.end_round(i, run.agents[i].play_round(run.global_step, run.steps_left, run.writer, run.tick))
                except AgentFailure as failure:  # diverged or crashed: retired, and the run goes on
                    run.end_round(i, failure)
        return run.finish(summary_extra(args, run.agents, precision, replay_worst_case, frame_shape))


# --------------------------------------------------------------------------------------
# what `main` builds the run from


SCRIPT = os.path.basename(__file__)[: -len(".py")]


def parse_args(argv: Optional[list[str]] = None) -> tuple[Args, list]:
    """The run's flags and its base agents, [(label, overrides, agent args)], all checked
    (dqn_command_line.py, which also says what a flag left at None means on each kind of game)."""
    return dqn_command_line.parse_args(Args, argv, SCRIPT)


def agent_classes(args: Args, agent_specs: list, num_actions: int, frame_shape: tuple[int, ...]):
    """What `start_run` builds the base agents with: (make_agent, link_agents); by default one
    replay memory that every agent's games fill (dqn_shared_replay.SharedReplay)."""
    def make_agent(i, agent_args, device, video):
        return DQNBaseAgent(i, agent_args, device, num_actions, video, frame_shape)

    if not args.share_replay:
        return make_agent, None
    from dqn_shared_replay import SharedReplay

    threads = args.learner_threads or min(len(agent_specs), os.cpu_count() or 1)

    def link_agents(agents, is_live):
        return SharedReplay(agents, is_live, args.buffer_size, args.train_agents, args.shared_target,
                            threads if args.train_agents == "all" else 1)

    return make_agent, link_agents


def summary_extra(args: Args, agents: list, precision: str, replay_worst_case: int, frame_shape) -> dict:
    """This script's own summary.json entries."""
    memories = [agents[0].rb] if args.share_replay else [a.rb for a in agents]
    return {
        "precision": precision,
        "architectures": [a.arch for a in agents],
        "learning_rates": [a.args.learning_rate for a in agents],
        "agent_updates": [a.updates for a in agents],
        # mean wall time of one gradient step with its minibatch draw, as the host sees it
        # (asynchronous on CUDA), over this process's steps
        "gradient_step_ms": [1000 * a.train_seconds / a.timed_updates if a.timed_updates else None
                             for a in agents],
        "agent_games": [a.games for a in agents],
        "agent_target_updates": [a.target_updates for a in agents],
        "replay_memories": len(memories),
        "train_agents": args.train_agents,
        # --shared-target: how often each agent's network became everyone's target
        "shared_target_choices": agents[0].shared.target_choices if args.shared_target else None,
        "replay_transitions": [len(rb) for rb in memories],
        "replay_bytes": [rb.nbytes for rb in memories],
        "replay_worst_case_bytes": replay_worst_case,
        "bytes_per_transition": FrameReplayBuffer.bytes_per_transition(frame_shape),
    }


def train(argv: Optional[list[str]] = None) -> dict:
    """`main` for your own code: a typed error is raised for you to catch, not printed and exited."""
    with raising_errors():
        return main(argv)


if __name__ == "__main__":
    main()
