"""dqn_atari_modsel.py's command line beyond its Args: what a flag left at None means on each kind
of game, which flags are one base agent's own (what --agents may set), and every check of the
flags, made before any agent is built; a bad value raises command_line.ConfigurationError in one
line."""

from __future__ import annotations

import math

from command_line import (apply_resume, base_agents, check_selection_args, fail, parse_command_line, require_positive,
                          require_unit_interval)
from env_setup import game_family
from q_networks import ARCHITECTURES, ATARI_ARCHITECTURES, MINATAR_ARCHITECTURES

# What a flag left at None means, per kind of game: CleanRL's dqn_atari on Atari; on MinAtar, the
# memory and learning start of Young & Tian's DQN (its 10x10 games need far fewer steps).
FAMILY_DEFAULTS = {
    "atari": {"architectures": list(ATARI_ARCHITECTURES), "architecture": "nature", "buffer_size": 1_000_000,
              "learning_starts": 80_000},
    "minatar": {"architectures": list(MINATAR_ARCHITECTURES), "architecture": "minatar", "buffer_size": 100_000,
                "learning_starts": 5_000},
}
# The Args fields that belong to one base agent (what --agents may override).
AGENT_KEYS = ("architecture", "learning_rate", "buffer_size", "gamma", "tau", "target_network_frequency", "batch_size",
              "start_e", "end_e", "exploration_fraction", "learning_starts", "train_frequency")


def check_agent_args(args, where: str, family: str) -> None:
    """One line and exit on a bad per-agent hyperparameter; `family`: atari or minatar."""
    fits = FAMILY_DEFAULTS[family]["architectures"]
    if args.architecture not in fits:
        if args.architecture in ARCHITECTURES:
            game = "a MinAtar game" if family == "minatar" else "an Atari game"
            fail(f"{where}architecture {args.architecture!r} is not for {args.env_id}, {game}; valid there: "
                 f"{', '.join(fits)}")
        fail(f"{where}unknown architecture {args.architecture!r}; valid: {', '.join(fits)}")
    require_positive(args, ("buffer_size", "batch_size", "target_network_frequency", "train_frequency"), where)
    if args.learning_starts < 0:
        fail(f"{where}learning_starts must be >= 0, got {args.learning_starts}")
    if not (math.isfinite(args.learning_rate) and args.learning_rate > 0):
        fail(f"{where}learning_rate must be positive and finite, got {args.learning_rate}")
    require_positive(args, ("exploration_fraction",), where)
    if not 0.0 < args.tau <= 1.0:
        fail(f"{where}tau must be in (0, 1], got {args.tau}")
    require_unit_interval(args, ("gamma", "start_e", "end_e"), where)


TRAIN_AGENTS = ("acting", "all")


# what every agent must have alike for --shared-target: one refresh clock, one gradient clock
SHARED_TARGET_ALIKE = ("target_network_frequency", "train_frequency", "learning_starts")


def check_sharing(args, agents: list) -> None:
    """--share-replay, --train-agents and --shared-target: one line and exit on a combination
    that cannot run. Fills --train-agents left at None: all with a shared memory."""
    if args.train_agents == "acting" and not args.share_replay and args.resume is None:  # a resumed run's is filled
        fail("--train-agents acting chooses who learns from the shared memory, and --no-share-replay gives each agent "
             "a memory of its own that only it learns from: drop --train-agents acting")
    if args.train_agents is None:
        args.train_agents = "all" if args.share_replay else "acting"
    if args.train_agents not in TRAIN_AGENTS:
        fail(f"unknown --train-agents {args.train_agents!r}; valid: {', '.join(TRAIN_AGENTS)}")
    if args.train_agents != "acting" and not args.share_replay:
        fail(f"--train-agents {args.train_agents} needs the shared memory: drop --no-share-replay (without it "
             f"each agent learns only from its own memory)")
    if args.learner_threads is not None and args.learner_threads < 1:
        fail(f"--learner-threads must be >= 1, got {args.learner_threads}")
    if args.shared_target and not (args.share_replay and args.train_agents == "all"):
        fail("--shared-target needs the shared memory with --train-agents all (the default): one target is chosen "
             "among agents that all learn from one memory at every step")
    if args.shared_target:
        for name in SHARED_TARGET_ALIKE:
            values = {getattr(agent_args, name) for _, _, agent_args in agents}
            if len(values) > 1:
                fail(f"--shared-target refreshes one target for all agents, but they differ in {name} "
                     f"({', '.join(str(v) for v in sorted(values))}); drop it from --agents")
    if args.share_replay:
        sized = [f"agent {i} ({label})" for i, (label, overrides, _) in enumerate(agents) if "buffer_size" in overrides]
        if sized:
            fail(f"the shared replay memory holds --buffer-size transitions for all agents, but {sized[0]} sets "
                 f"its own buffer_size; drop it from --agents, or give --no-share-replay for one memory per agent")


def resolve_family_defaults(args) -> str:
    """Fill the flags left at None with the defaults of the env's kind of game; returns the kind."""
    family = game_family(args.env_id)
    for name, value in FAMILY_DEFAULTS[family].items():
        if name != "architectures" and getattr(args, name) is None:
            setattr(args, name, value)
    if family == "minatar" and args.capture_video:
        fail(f"--capture-video records Atari screens; {args.env_id}'s 10x10 grids are not recorded: leave the flag out")
    return family


def parse_args(args_class: type, argv: list[str] | None, script: str) -> tuple:
    """The run's flags (`args_class`: the script's Args) and its base agents, [(label, overrides,
    agent args)], all checked."""
    args = apply_resume(parse_command_line(args_class, argv), argv, script)
    if args.architecture is not None and args.agents is None and args.resume is None:
        fail("--architecture is the network of --agents entries that name none, and the candidates here "
             "(--architectures, or the default ones) each name theirs; give --architectures "
             f"{args.architecture}, or --agents")
    family = resolve_family_defaults(args)
    agents = base_agents(args, AGENT_KEYS, "architectures", "architecture", FAMILY_DEFAULTS[family]["architectures"])
    check_sharing(args, agents)
    check_selection_args(args, len(agents))
    check_agent_args(args, "", family)
    for i, (label, _, agent_args) in enumerate(agents):
        check_agent_args(agent_args, f"agent {i} ({label}): ", family)
    return args, agents
