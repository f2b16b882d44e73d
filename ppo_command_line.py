"""ppo_mujoco_modsel.py's command line beyond its Args: the default candidates, which flags are
one base agent's own (what --agents may set), and every check of the flags, made before any
agent is built; a bad value raises command_line.ConfigurationError in one line."""

from __future__ import annotations

import math

import ppo_presets
from command_line import (apply_resume, base_agents, check_selection_args, fail, parse_command_line, require_positive,
                          require_unit_interval)
from ppo_fast import HIDDEN_ACTIVATIONS

PAPER_LEARNING_RATES = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6]
# The default candidates' update rules: the single runs a PPO user would make instead (CleanRL's
# default config, rsl_rl's KL-adaptive step size) and the paper's rate that is best alone on most
# benchmark envs.
DEFAULT_RULES = ["learning_rate=0.0003,anneal_lr=True", "learning_rate=0.001,desired_kl=0.01", "learning_rate=0.0001"]
# Their one policy starts with narrower action noise than CleanRL's (log-std 0): the start chosen
# on the benchmark's envs, each judged on the others (docs/results.md, "What tuning finds").
DEFAULT_LOG_STD_INIT = -0.5
DEFAULT_AGENTS = [f"{rule},log_std_init={DEFAULT_LOG_STD_INIT}" for rule in DEFAULT_RULES]
# The Args fields that belong to one base agent (what --agents may override).
AGENT_KEYS = ("learning_rate", "anneal_lr", "num_steps", "gamma", "gae_lambda", "num_minibatches", "update_epochs",
              "norm_adv", "clip_coef", "clip_vloss", "ent_coef", "vf_coef", "max_grad_norm", "target_kl", "desired_kl",
              "hidden_size", "activation", "ortho_init", "log_std_init")


SHARE_CORRECTIONS = ("behaviour", "dual_clip", "decoupled")
SHARE_FROM = ("all", "better")


def check_agent_args(args, label: str | None) -> None:
    """One line and exit on a bad per-agent hyperparameter; sets the sizes derived from them."""
    where = "" if label is None else f"agent {label}: "
    if not (math.isfinite(args.learning_rate) and args.learning_rate > 0):
        fail(f"{where}the learning rate must be positive and finite, got {args.learning_rate}")
    if args.num_steps <= 0 or args.num_minibatches <= 0 or args.num_steps % args.num_minibatches != 0:
        fail(f"{where}num_steps ({args.num_steps}) must be a positive multiple of num_minibatches "
             f"({args.num_minibatches})")
    require_positive(args, ("update_epochs", "hidden_size"), where)
    if args.activation not in HIDDEN_ACTIVATIONS:
        fail(f"{where}unknown activation {args.activation!r}; valid: {', '.join(HIDDEN_ACTIVATIONS)}")
    if not math.isfinite(args.log_std_init):
        fail(f"{where}log_std_init must be finite, got {args.log_std_init}")
    require_unit_interval(args, ("gamma", "gae_lambda"), where)
    require_positive(args, ("clip_coef", "max_grad_norm"), where)
    for key in ("ent_coef", "vf_coef"):
        if not (math.isfinite(getattr(args, key)) and getattr(args, key) >= 0):
            fail(f"{where}{key} must be zero or positive and finite, got {getattr(args, key)}")
    for key in ("target_kl", "desired_kl"):  # optional; when given, a positive KL
        value = getattr(args, key)
        if value is not None and not (math.isfinite(value) and value > 0):
            fail(f"{where}{key} must be positive and finite, got {value}")
    if args.desired_kl is not None and args.anneal_lr:
        fail(f"{where}desired_kl and anneal_lr both set the step size; choose one of them")
    args.minibatch_size = args.num_steps // args.num_minibatches


def parse_args(args_class: type, argv: list[str] | None, script: str) -> tuple:
    """The run's flags (`args_class`: the script's Args) and its base agents, [(label, overrides,
    agent args)], all checked."""
    args = apply_resume(parse_command_line(args_class, argv), argv, script)
    if args.agents is None and args.learning_rates is None and args.resume is None:
        args.agents = list(DEFAULT_AGENTS)  # recorded so; a run checkpointed with neither had the paper's rates
    agents = base_agents(args, AGENT_KEYS, "learning_rates", "learning_rate", PAPER_LEARNING_RATES,
                         presets=ppo_presets.PRESETS, find_preset=ppo_presets.preset_name)
    check_selection_args(args, len(agents), holdout_refusal=None if args.shared_policy else
                         "--no-shared-policy trains independent agents: drop it")
    from ppo_shared_policy import check_holdout_args, check_shared_policy

    check_holdout_args(args)
    if args.share_correction not in SHARE_CORRECTIONS:
        fail(f"unknown --share-correction {args.share_correction!r}; valid: {', '.join(SHARE_CORRECTIONS)}")
    if args.share_from not in SHARE_FROM:
        fail(f"unknown --share-from {args.share_from!r}; valid: {', '.join(SHARE_FROM)}")
    if args.share_epochs is not None and args.share_epochs <= 0:
        fail(f"--share-epochs must be positive, got {args.share_epochs}")
    shaping = [flag for flag, given in (("--share-epochs", args.share_epochs is not None),
                                        ("--share-correction", args.share_correction != args_class.share_correction),
                                        ("--share-dual-clip", args.share_dual_clip != args_class.share_dual_clip),
                                        ("--share-from", args.share_from != args_class.share_from)) if given]
    if shaping and not args.share_rollouts:
        fail(f"{', '.join(shaping)} shape{'s' if len(shaping) == 1 else ''} --share-rollouts, which is off; add "
             f"--no-shared-policy --share-rollouts, or drop {', '.join(shaping)}")
    check_agent_args(args, None)
    if args.shared_policy:
        check_shared_policy(args, agents)
    for i, (label, _, agent_args) in enumerate(agents):
        check_agent_args(agent_args, f"{i} ({label})")
        if args.share_correction == "dual_clip" and not args.share_dual_clip > 1 + agent_args.clip_coef:
            fail(f"--share-dual-clip must exceed 1 + agent {i}'s clip_coef ({1 + agent_args.clip_coef:g}), "
                 f"got {args.share_dual_clip:g}")
    return args, agents
