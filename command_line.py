"""The command line both experiment scripts share: the typed errors and their exit statuses,
the run-level and selector flags (`SelectionArgs`, which both scripts' `Args` extend), their one
validation before anything is built (`check_selection_args`), `--agents` (`base_agents`), the
selector and return normaliser the flags ask for (`selector_from_args`), tyro's parse with one
line for what it cannot read (`parse_command_line`) and `--resume`'s arguments (`apply_resume`).

Library code raises `ConfigurationError` (exit status 2) through `fail`; only the scripts' `main`
prints it, as one line, and exits (`exit_on_error`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import tempfile
import typing
from dataclasses import dataclass
from typing import NoReturn, Optional

from checkpoints import RESUMABLE_EXIT
from model_selectors import NORMALIZATIONS, SELECTORS, ReturnNormalizer, Selector, make_selector, selector_param_names


NO_AGENT_LEFT_EXIT = 3  # every agent the selector could play has failed (2: bad input, 75: resume me)


CONFIGURATION_EXIT = 2


class ModselError(Exception):
    """What the library raises where a run cannot go on; `exit_status` is what an entry point
    (a script's `main`, through `exit_on_error`) exits with after printing the message."""

    exit_status = 1
    prefix = "error: "

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class ConfigurationError(ModselError, ValueError):
    """A bad flag, agent setting, env id or run folder: raised before any expensive work starts;
    the message names what is wrong and what to do instead."""

    exit_status = CONFIGURATION_EXIT


class RunStopped(ModselError):
    """The run stopped cleanly on a preemption signal; the message says whether a checkpoint
    was written and how to resume."""

    exit_status = RESUMABLE_EXIT  # checkpoints': stopped cleanly, resume with --resume
    prefix = ""


class NoAgentLeft(ModselError):
    """Every agent failed; summary.json and TensorBoard were written first (`summary`)."""

    exit_status = NO_AGENT_LEFT_EXIT

    def __init__(self, message: str, summary: dict | None = None):
        super().__init__(message)
        self.summary = summary


class exit_on_error:
    """The entry points' side of the typed errors: `with exit_on_error(): ...` turns a
    ModselError into its one line on stderr and its exit status (inside `raising_errors`, the
    error goes through)."""

    passing = 0  # the `raising_errors` blocks open

    def __enter__(self):
        return self

    def __exit__(self, kind, error, traceback) -> bool:
        if isinstance(error, ModselError) and not exit_on_error.passing:
            print(f"{error.prefix}{error}", file=sys.stderr, flush=True)
            sys.exit(error.exit_status)
        return False


@contextlib.contextmanager
def raising_errors():
    """A script's `main` called from code: its typed errors are raised, not printed and exited."""
    exit_on_error.passing += 1
    try:
        yield
    finally:
        exit_on_error.passing -= 1


@dataclass
class SelectionArgs:
    """Flags shared by ppo_mujoco_modsel.py and dqn_atari_modsel.py (their `Args` extend it)."""

    exp_name: str = "modsel"
    """the name of this experiment"""
    seed: int = 1
    """seed of the experiment; agent i derives its own seeds from (seed, i)"""
    torch_deterministic: bool = True
    """if toggled, `torch.backends.cudnn.deterministic=True`"""
    cuda: bool = True
    """if toggled, the networks run on CUDA when it is available (else on the CPU)"""
    capture_video: bool = False
    """whether to capture videos of the agents' episodes (into the run folder)"""
    save_model: bool = False
    """whether to save the agents and the selector into the run folder at the end"""
    eval_episodes: int = 0
    """episodes the recommended agent plays at the end on a fresh env, as scripts/evaluate.py plays them (0: none)"""
    track: bool = False
    """if toggled, the run is tracked with Weights and Biases (every TensorBoard scalar is synced)"""
    wandb_project_name: str = "modsel-rl"
    """the wandb's project name"""
    wandb_entity: Optional[str] = None
    """the entity (team) of wandb's project"""
    runs_dir: str = "runs"
    """the folder that holds the run folders"""
    progress: bool = True
    """print a compact progress line every few seconds"""
    run_name: Optional[str] = None
    """the run folder's name under --runs-dir (None: CleanRL's env__exp__selector__seed__time)"""
    checkpoint_every: float = 600.0
    """seconds of wall time between checkpoints, each written at the end of an episode into the run folder (0: none)"""
    keep_checkpoint: bool = False
    """keep the last checkpoint when the run finishes, so that --resume RUN --total-timesteps N takes it on to a larger budget"""
    resume: Optional[str] = None
    """continue the run in this folder from its last checkpoint, with the arguments recorded there"""
    preempt_grace: float = 60.0
    """on SIGUSR1 or SIGTERM (then at most 20), seconds the current episode may take to finish before it is dropped; exit 75"""

    # model selection
    selector: str = "trend_halving"
    """the model selector: trend_halving (default); the paper's d3rb, ed2rb, classic, corral, exp3, ucb; d3rb_budget, successive_halving, round_robin (the grid), fixed; holdout (PPO, on held-out data)"""
    fixed_agent: int = 0
    """the agent that `--selector fixed` always picks"""
    selector_c: Optional[float] = None
    """confidence-width constant c of the d3rb family, ed2rb, classic (None: 1, the paper's; d3rb_budget 0.25)"""
    selector_delta: Optional[float] = None
    """confidence delta of the d3rb family, ed2rb, classic, ucb (None: 0.01, the paper's)"""
    selector_d_min: Optional[float] = None
    """initial regret coefficient d_min of the d3rb family and ed2rb (None: 1, the paper's)"""
    selector_horizon: Optional[int] = None
    """rounds T for corral, and for successive_halving and trend_halving with --selector-schedule rounds (None: budget / episode step limit)"""
    selector_window: Optional[int] = None
    """episodes in each agent's recent statistics, for d3rb_budget and trend_halving (None: 20)"""
    selector_warmup: Optional[float] = None
    """d3rb_budget: first share of the step budget played in turn, nobody judged (None: 0.1)"""
    selector_commit: Optional[float] = None
    """d3rb_budget: last share of the step budget given to the best recent agent (None: 0.2)"""
    selector_eta: Optional[int] = None
    """successive_halving and trend_halving keep the best 1/eta of the agents at each rung (None: 2 and 3)"""
    selector_schedule: Optional[str] = None
    """successive_halving and trend_halving count rungs in shares of the step budget or of the round horizon: steps, rounds (None: steps)"""
    selector_early_stop: bool = False
    """trend_halving drops an agent that is clearly beaten and not improving once 1/eta of a rung has passed, instead of playing it to the rung's end"""
    selector_incumbent: Optional[int] = None
    """trend_halving's safe selection: this agent is never dropped early and survives every rung unless another is ahead with confidence (None: none)"""
    return_range: Optional[tuple[float, float]] = None
    """fixed LOW HIGH range for return normalisation (None: the adaptive --return-normalization)"""
    return_normalization: str = "minmax"
    """adaptive normalisation: minmax (re-normalise all rewards when the range moves), quantile (5%/95%), arrival (the paper's)"""


# Each selector parameter of model_selectors and the SelectionArgs field that sets it.
SELECTOR_FLAGS = {"agent": "fixed_agent", "c": "selector_c", "delta": "selector_delta", "d_min": "selector_d_min",
                  "horizon": "selector_horizon", "window": "selector_window", "warmup": "selector_warmup",
                  "commit": "selector_commit", "eta": "selector_eta", "schedule": "selector_schedule",
                  "early_stop": "selector_early_stop", "incumbent": "selector_incumbent"}


def flag_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def _selector_flags_given(args: SelectionArgs) -> list[str]:
    """The selector parameters this command line sets (a flag at its default sets nothing)."""
    defaults = {"fixed_agent": 0, "selector_early_stop": False}
    return [param for param, field in SELECTOR_FLAGS.items() if getattr(args, field) != defaults.get(field)]


HOLDOUT_ELSEWHERE = "these agents are independent learners, each on its own data: choose another --selector"


def check_selection_args(args: SelectionArgs, num_agents: int, holdout_refusal: str | None = HOLDOUT_ELSEWHERE) -> None:
    """Raise ConfigurationError on a bad shared flag, before anything is built or written.
    `holdout_refusal`: why these agents cannot serve --selector holdout, as the end of its
    one-line refusal; None where they can (their updates are compared on held-out data)."""
    if args.selector not in SELECTORS:
        fail(f"unknown selector {args.selector!r}; choose one of: {', '.join(SELECTORS)}")
    if args.selector == "holdout" and holdout_refusal is not None:
        fail(f"--selector holdout compares the update rules of one shared PPO policy on held-out data; "
             f"{holdout_refusal}")
    takes = selector_param_names(args.selector)
    ignored = [param for param in _selector_flags_given(args) if param not in takes]
    if ignored:
        valid = sorted(flag_name(SELECTOR_FLAGS[p]) for p in takes if p in SELECTOR_FLAGS)
        fail(f"--selector {args.selector} does not take {', '.join(flag_name(SELECTOR_FLAGS[p]) for p in ignored)}; "
             f"it takes {', '.join(valid) if valid else 'no selector flag'}")
    if args.selector_horizon is not None and args.selector in ("successive_halving", "trend_halving") and \
            (args.selector_schedule or "steps") == "steps":
        fail(f"--selector-horizon counts the rounds of --selector-schedule rounds; --selector {args.selector} "
             f"counts its rungs in steps now: add --selector-schedule rounds, or drop --selector-horizon")
    if args.selector == "fixed" and not 0 <= args.fixed_agent < num_agents:
        fail(f"--fixed-agent {args.fixed_agent} is out of range for {num_agents} agent(s) (0..{num_agents - 1})")
    if args.seed < 0:
        fail(f"--seed must be >= 0, got {args.seed}")
    if args.total_timesteps <= 0:
        fail(f"--total-timesteps must be positive, got {args.total_timesteps}")
    if getattr(args, "torch_threads", 1) <= 0:  # a flag of the torch scripts, not of every learner
        fail(f"--torch-threads must be positive, got {args.torch_threads}")
    if args.return_range is not None and not args.return_range[0] < args.return_range[1]:
        fail(f"--return-range needs LOW < HIGH, got {args.return_range[0]} {args.return_range[1]}")
    if not (args.checkpoint_every >= 0 and math.isfinite(args.checkpoint_every)):
        fail(f"--checkpoint-every takes seconds >= 0 (0 turns checkpoints off), got {args.checkpoint_every}")
    if not args.preempt_grace >= 0:
        fail(f"--preempt-grace takes seconds >= 0, got {args.preempt_grace}")
    if args.run_name is not None and (args.run_name in ("", ".", "..") or "/" in args.run_name):
        fail(f"--run-name must be a plain folder name (no '/'), got {args.run_name!r}")
    if args.resume is None:
        check_runs_dir(args.runs_dir)
    if args.resume is None and args.run_name is not None:
        existing = os.path.join(args.runs_dir, args.run_name)
        if os.path.exists(existing):
            fail(f"run folder {existing} already exists; continue it with --resume {existing}, "
                 f"or choose another --run-name")
    if args.eval_episodes < 0:
        fail(f"--eval-episodes must be >= 0 (0: no evaluation), got {args.eval_episodes}")
    if not args.track:
        given = [flag for flag, value, default in (("--wandb-project-name", args.wandb_project_name, "modsel-rl"),
                                                   ("--wandb-entity", args.wandb_entity, None)) if value != default]
        if given:
            fail(f"{', '.join(given)} name{'s' if len(given) == 1 else ''} the W&B run of --track, which is off; "
                 f"add --track, or drop {', '.join(given)}")
    if args.track:
        try:
            import wandb  # noqa: F401
        except ImportError:
            fail("--track needs wandb: pip install wandb")
        if not wandb_ready():
            fail("--track needs a W&B login: run `wandb login` (or set WANDB_API_KEY), or set WANDB_MODE=offline "
                 "to keep the W&B run on this machine")
    if args.capture_video:
        try:
            import moviepy  # noqa: F401  (gymnasium's RecordVideo needs it)
        except ImportError:
            fail("--capture-video needs moviepy: pip install moviepy")
    if args.return_normalization not in NORMALIZATIONS:
        fail(f"unknown --return-normalization {args.return_normalization!r}; choose one of: "
             f"{', '.join(NORMALIZATIONS)}")


def check_runs_dir(runs_dir: str) -> None:
    """Refuse a --runs-dir that is a file or where no folder can be made, before anything is written."""
    if os.path.exists(runs_dir) and not os.path.isdir(runs_dir):
        fail(f"--runs-dir {runs_dir} is a file, not a folder; name a folder for the run folders")
    parent = os.path.abspath(runs_dir)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        fail(f"--runs-dir {runs_dir}: {parent} is a file, not a folder; name a folder for the run folders")
    try:  # the one test that holds for root, read-only mounts and /sys alike: make a folder there
        os.rmdir(tempfile.mkdtemp(prefix=".modsel-write-test-", dir=parent))
    except OSError as e:
        fail(f"--runs-dir {runs_dir}: no folder can be made in {parent} ({e.strerror or e}); "
             f"name a folder you can write to")


def wandb_ready() -> bool:
    """Whether wandb.init would find what it needs: offline or disabled, or an API key (the
    environment's, the netrc's or its settings')."""
    if os.environ.get("WANDB_API_KEY") or os.environ.get("WANDB_MODE", "").lower() in ("offline", "disabled",
                                                                                        "dryrun"):
        return True
    try:
        from wandb.sdk import wandb_setup
        from wandb.sdk.lib import wbauth

        settings = wandb_setup.singleton().settings
        if settings.mode in ("offline", "disabled", "dryrun"):
            return True
        return bool(settings.api_key or wbauth.read_netrc_auth(host=settings.base_url))
    except Exception:  # noqa: BLE001 - a wandb whose internals differ: let wandb.init say what it lacks
        return True


# Short names for agent labels; a key not listed keeps its own name.
LABEL_NAMES = {
    "learning_rate": "lr", "ent_coef": "ent", "clip_coef": "clip", "vf_coef": "vf", "num_steps": "steps",
    "num_minibatches": "minibatches", "update_epochs": "epochs", "gae_lambda": "lambda", "max_grad_norm": "grad_norm",
    "target_kl": "kl", "hidden_size": "width", "target_network_frequency": "target_freq",
    "exploration_fraction": "explore", "learning_starts": "starts", "train_frequency": "train_freq",
    "buffer_size": "buffer", "batch_size": "batch", "architecture": "", "activation": "", "log_std_init": "log_std",
    "ortho_init": "ortho",
}


def _parse_value(text: str, kind, what: str):
    """`text` as a value of type `kind` (int, float, bool, str or Optional of one), as tyro reads it."""
    if typing.get_origin(kind) is typing.Union:
        if text == "None":
            return None
        kind = next(k for k in typing.get_args(kind) if k is not type(None))
    if kind is bool:
        if text in ("True", "true", "1"):
            return True
        if text in ("False", "false", "0"):
            return False
        raise ValueError(f"{what} takes True or False, got {text!r}")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"{what} takes an integer, got {text!r}") from None
    if kind is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{what} takes a number, got {text!r}") from None
    return text


def check_overridden(args, agent_keys: tuple[str, ...], specs: list[dict]) -> None:
    """Refuse a run-level per-agent flag that every agent sets for itself: it would change nothing."""
    if args.resume is not None:  # the run was started with these flags and checked then
        return
    # a key whose default is None is filled in by the script (the kind of game's), not by the user
    defaults = {f.name: f.default for f in dataclasses.fields(args) if f.default is not None}
    for key in agent_keys:
        if key in defaults and getattr(args, key) != defaults[key] and specs and all(key in spec for spec in specs):
            source = "--agents entry" if args.agents is not None else "candidate"
            fail(f"{flag_name(key)} is the value of agents that leave {key} unset, and every {source} sets its own "
                 f"(the default candidates too); set it in --agents instead, or drop {flag_name(key)}")


def agent_label(overrides: dict) -> str:
    """A short label from an agent's overrides, e.g. `lr=1e-4,ent=0.01` or `nature,lr=2.5e-4`."""
    parts = []
    for key, value in overrides.items():
        shown = f"{value:g}" if isinstance(value, float) else str(value)
        name = LABEL_NAMES.get(key, key)
        parts.append(f"{name}={shown}" if name else shown)
    return ",".join(parts) or "defaults"


def base_agents(args, agent_keys: tuple[str, ...], shortcut: str, shortcut_key: str, paper_default: list, *,
                presets: dict[str, dict] | None = None, find_preset=None) -> list:
    """Each base agent's (label, overrides, args), from `--agents` or the `shortcut` list flag.

    `--agents` entries are "key=value,key=value" over `agent_keys` (the fields of `args` that
    belong to one base agent), each value parsed with its field's type; an entry may start with
    the name of one of `presets` (found by `find_preset(text)`, which returns its key or None),
    whose values the key=value items after it override. Without either flag the agents are
    `paper_default` through the shortcut. An agent's args are `args` with its overrides. Exits
    with one line naming the agent, the key and the valid keys on bad input.
    """
    shortcut_values = getattr(args, shortcut)
    if args.agents is not None and shortcut_values is not None:
        fail(f"give either --agents or --{shortcut.replace('_', '-')}, not both "
             f"(--{shortcut.replace('_', '-')} X Y is --agents {shortcut_key}=X {shortcut_key}=Y)")
    if args.agents is None:
        values = paper_default if shortcut_values is None else shortcut_values
        if len(values) == 0:
            fail(f"--{shortcut.replace('_', '-')} needs at least one value")
        specs = [{shortcut_key: v} for v in values]
    else:
        if len(args.agents) == 0:
            fail("--agents needs at least one agent, e.g. --agents learning_rate=3e-4")
        hints = typing.get_type_hints(type(args))
        specs, labels = [], []
        known = f"; presets: {', '.join(presets)}" if presets else ""
        for index, entry in enumerate(args.agents):
            overrides, preset = {}, None
            for position, item in enumerate(filter(None, (part.strip() for part in entry.split(",")))):
                key, sep, text = item.partition("=")
                key = key.strip().replace("-", "_")
                where = f"--agents entry {index} ({entry!r})"
                if not sep and presets and position == 0 and find_preset(item) is not None:
                    preset = find_preset(item)
                    continue
                if not sep or not key:
                    kind = "neither key=value nor a preset" if presets else "not key=value"
                    fail(f"{where}: {item!r} is {kind}; valid keys: {', '.join(agent_keys)}{known}")
                if key not in agent_keys:
                    kind = "a run-level setting, the same for every agent" if hasattr(args, key) else "unknown"
                    fail(f"{where}: {key!r} is {kind}; valid keys: {', '.join(agent_keys)}")
                if key in overrides:
                    fail(f"{where}: {key!r} is given twice")
                try:
                    overrides[key] = _parse_value(text.strip(), hints[key], f"{where}: {key}")
                except ValueError as e:
                    fail(str(e))
            labels.append(agent_label(overrides) if preset is None else
                          ",".join([preset, *([agent_label(overrides)] if overrides else [])]))
            specs.append(overrides if preset is None else {**presets[preset], **overrides})
        check_overridden(args, agent_keys, specs)
        return [(label, o, dataclasses.replace(args, **o)) for label, o in zip(labels, specs)]
    check_overridden(args, agent_keys, specs)
    return [(agent_label({shortcut_key: o[shortcut_key]}), o, dataclasses.replace(args, **o)) for o in specs]


def require_positive(args, keys: tuple[str, ...], where: str = "") -> None:
    """ConfigurationError naming the first of `keys` whose value in `args` is not positive."""
    for key in keys:
        if not getattr(args, key) > 0:
            fail(f"{where}{key} must be positive, got {getattr(args, key)}")


def require_unit_interval(args, keys: tuple[str, ...], where: str = "") -> None:
    """ConfigurationError naming the first of `keys` whose value in `args` is outside [0, 1] (or NaN)."""
    for key in keys:
        if not 0.0 <= getattr(args, key) <= 1.0:
            fail(f"{where}{key} must lie in [0, 1], got {getattr(args, key)}")


def one_line(e: BaseException) -> str:
    """An exception's message on one line (its type name if the message is empty)."""
    return " ".join(str(e).split()) or type(e).__name__


def fail(message: str) -> NoReturn:
    """Raise ConfigurationError(message): an entry point prints it as one line and exits 2."""
    raise ConfigurationError(message)


def build_selector(name: str, num_agents: int, *, seed: int, horizon: int, fixed_agent: int = 0,
                   **constants) -> Selector:
    """Map the scripts' --selector-* flags onto `make_selector`, passing each selector only the
    parameters it takes; a constant given as None keeps that selector's own default. Raises
    ValueError with the valid choices on bad input."""
    flags = {"horizon": horizon, "agent": fixed_agent, **{k: v for k, v in constants.items() if v is not None}}
    accepted = selector_param_names(name)
    return make_selector(name, num_agents, seed=seed, **{k: v for k, v in flags.items() if k in accepted})


def estimate_horizon(total_timesteps: int, episode_steps: int | None) -> int:
    """Rounds a budget of `total_timesteps` allows if episodes last `episode_steps` steps.

    Episodes that end early mean more rounds, so with the env's step limit this is a lower
    bound; it is what Corral's γ = 1/T and β = e^{1/ln T} need, and it is never below 2.
    """
    steps = episode_steps if episode_steps and episode_steps > 0 else 1000
    return max(2, math.ceil(total_timesteps / steps))


def selector_from_args(args, num_agents: int, episode_steps: int | None) -> tuple[Selector, ReturnNormalizer, int]:
    """The selector, return normaliser and horizon T asked for by the flags both scripts share
    (--selector, --fixed-agent, --selector-*, --return-*, --total-timesteps, --seed).
    Exits with one line on a bad value, before anything is built or written."""
    horizon = args.selector_horizon
    if horizon is None:
        horizon = estimate_horizon(args.total_timesteps, episode_steps)
    try:
        selector = build_selector(
            args.selector,
            num_agents,
            seed=args.seed,
            horizon=horizon,
            fixed_agent=args.fixed_agent,
            c=args.selector_c,
            delta=args.selector_delta,
            d_min=args.selector_d_min,
            window=args.selector_window,
            warmup=args.selector_warmup,
            commit=args.selector_commit,
            eta=args.selector_eta,
            schedule=args.selector_schedule,
            early_stop=args.selector_early_stop,
            incumbent=args.selector_incumbent,
        )
        if args.return_range is not None:
            normalizer = ReturnNormalizer(*args.return_range)
        else:
            normalizer = ReturnNormalizer(mode=args.return_normalization)
    except ValueError as e:
        fail(_name_the_flag(str(e)))
    return selector, normalizer, horizon


def _name_the_flag(message: str) -> str:
    """A selector's message about its parameter ("window must be ...") as one about the flag."""
    for param, field in SELECTOR_FLAGS.items():
        for spelled in (param, param.replace("_", " ")):
            if message.startswith(f"{spelled} must") or message.startswith(f"fixed {spelled} must"):
                return flag_name(field) + message[message.index(" must"):]
    return message


_BOX = "╭╮╰╯│─"


def parse_command_line(cls, argv: Optional[list[str]]):
    """tyro.cli(cls, args=argv), with a command line it cannot read refused in one line (tyro
    draws a box of several) naming the flag and what it takes; --help is printed as tyro prints it."""
    import contextlib
    import io
    import re

    import tyro

    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(cls, args=argv)
    except SystemExit as stop:
        if not stop.code:
            sys.stderr.write(captured.getvalue())
            raise
        lines = [line.strip(_BOX + " ") for line in captured.getvalue().splitlines()]
        lines = [line for line in lines if line]
        box_title = lines[0] if lines else ""
        body = []
        for line in lines[1:]:
            if not line.strip("─ ") or line.startswith(("Argument helptext", "For full helptext")):
                break
            body.append(line)
        text = " ".join(body) or box_title or "the command line could not be read"
        number = re.match(r"Error parsing (--[\w-]+): (?:invalid literal for (int)\(\)[^:]*|could not convert string "
                          r"to (float)): '(.*)'", text)
        if number:
            flag, integer, _, value = number.groups()
            text = f"{flag} takes {'an integer' if integer else 'a number'}, got {value!r}"
        fail(f"{text.rstrip('.')}; see --help")


def apply_resume(args: SelectionArgs, argv: Optional[list[str]], script: str) -> SelectionArgs:
    """With --resume RUN_DIR: the arguments recorded in that run's checkpoint, with the harmless
    flags of this command line (checkpoints.HARMLESS_ON_RESUME). Exits with one line if the folder cannot be resumed or a flag would
    change the experiment. Without --resume: `args` as they are."""
    if args.resume is None:
        return args
    from checkpoints import resumed_args

    return resumed_args(args, argv, script, fail)
