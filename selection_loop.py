"""The selection loop both experiment scripts run (arXiv 2512.02214, Algorithm 2) and the flags
it takes.

- `SelectionArgs`: the run-level and selector flags both scripts' `Args` inherit;
- `check_selection_args`: their one validation, before anything is built;
- `selector_from_args`: the selector and return normaliser those flags ask for;
- `run_selection`: the loop itself. Each round the selector picks an agent, that agent plays
  one whole episode and learns from it, and the episode's normalised return updates the
  selector;
- `run_experiment`: one whole run of a script around the loop, in four steps: `set_up_run`,
  `resume_run` (with --resume), `play_run` (checkpoints, preemption) and `finish_run`.

A base agent that fails (a non-finite return, loss, parameter or action, an env that raises,
a floating-point error in its update) raises `AgentFailure` from its episode; the loop retires
it and goes on with the others. When no agent is left to play, the run ends with exit status
`NO_AGENT_LEFT_EXIT` after writing its summary.

What the loop logs lives in `run_logging.py`; the agents live in the scripts.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import sys
import tempfile
import time
import typing
from dataclasses import dataclass
from typing import NoReturn, Optional

import numpy as np

from checkpoints import RESUMABLE_EXIT
from model_selectors import (
    NORMALIZATIONS,
    SELECTORS,
    HeldOutChoice,
    ReturnNormalizer,
    Selector,
    make_selector,
    observe_return,
    selector_param_names,
)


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
    ModselError into its one line on stderr and its exit status."""

    def __enter__(self):
        return self

    def __exit__(self, kind, error, traceback) -> bool:
        if isinstance(error, ModselError):
            print(f"{error.prefix}{error}", file=sys.stderr, flush=True)
            sys.exit(error.exit_status)
        return False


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
    """the model selector: trend_halving (default), the paper's d3rb and its baselines ed2rb, classic, corral, exp3, ucb; d3rb_budget, successive_halving, round_robin (the grid), fixed; holdout (PPO under --shared-policy: each update's rule chosen on held-out data)"""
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


MINATAR_GAMES = ("asterix", "breakout", "freeway", "seaquest", "space_invaders")


def register_minatar() -> bool:
    """Register MinAtar's gymnasium ids (MinAtar/<Game>-v0, -v1, as minatar.gym names them) once;
    gymnasium 1.x no longer loads the entry point minatar declares for it. False where minatar is
    not installed. The package itself is imported only when a game is made: it imports seaborn
    and scipy, seconds that an Atari or MuJoCo run would pay for nothing."""
    import importlib.util

    import gymnasium as gym

    if "MinAtar/Breakout-v1" in gym.envs.registry:
        return True
    if importlib.util.find_spec("minatar") is None:
        return False
    for game in MINATAR_GAMES:
        name = game.title().replace("_", "")
        for version, minimal in (("v0", False), ("v1", True)):
            gym.register(id=f"MinAtar/{name}-{version}", entry_point="minatar.gym:BaseEnv",
                         kwargs=dict(game=game, use_minimal_action_set=minimal))
    return True


def env_family(env_id: str) -> str | None:
    """Which kind of env `env_id` is registered as: atari, minatar, mujoco or other (None: no such
    id), so that a script given an env it does not take can name the one that does."""
    import gymnasium as gym

    try:
        import ale_py

        gym.register_envs(ale_py)
    except ImportError:
        pass
    register_minatar()
    spec = gym.envs.registry.get(env_id)
    if spec is None:
        return None
    entry = str(spec.entry_point).lower()
    for family in ("ale_py", "minatar", "mujoco"):
        if family in entry:
            return "atari" if family == "ale_py" else family
    return "other"


def find_wrapper(env, cls: type):
    """The wrapper of type `cls` in `env`'s stack (the agents read their normalisation and
    life-loss wrappers' state through it); LookupError if there is none."""
    import gymnasium as gym

    while isinstance(env, gym.Wrapper):
        if isinstance(env, cls):
            return env
        env = env.env
    raise LookupError(f"{cls.__name__} not found in the wrapper stack")


def require_positive(args, keys: tuple[str, ...], where: str = "") -> None:
    """ConfigurationError naming the first of `keys` whose value in `args` is not positive."""
    for key in keys:
        if not getattr(args, key) > 0:
            fail(f"{where}{key} must be positive, got {getattr(args, key)}")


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


def run_selection(selector: Selector, normalizer: ReturnNormalizer, logger, total_timesteps: int,
                  play, *, start_step: int = 0, agent_seconds: list[float] | None = None,
                  after_round=None, side_failures=None) -> tuple[int, list[float]]:
    """The paper's Algorithm 2 over one step budget, shared by both scripts.

    Each round the selector picks agent i; `play(i, global_step, steps_left)` runs one whole
    episode of that agent (acting and learning) and returns (finished, return, length, steps
    taken); the selector is updated with the return through `normalizer`. An episode cut short
    by the budget ends the loop and is not reported. An agent whose episode raises
    `AgentFailure`, or returns a NaN/inf return, is retired (`selector.retire`, logged): its
    partial episode is not reported, its steps stay counted. The loop also ends when the
    selector has no agent left to play. `after_round(global_step, agent_seconds)` runs at every
    round boundary (checkpoints); a resumed run starts at `start_step` with the `agent_seconds`
    it had. With agents that learn from each other's data, an agent may fail while another one
    plays: `side_failures()` gives those [(agent, reason)] after each round, and they are retired
    the same way.

    Returns (global step reached, seconds spent inside each agent's episodes).
    """
    writer = logger.writer
    global_step = start_step
    agent_seconds = [0.0] * logger.num_agents if agent_seconds is None else list(agent_seconds)
    range_warned = False

    def retire_side_failures() -> None:
        # before any checkpoint of this round: a resumed run must not play them again
        for j, reason in side_failures() if side_failures is not None else ():
            if not selector.retired[j]:
                selector.retire(j)
                logger.log_retired(global_step, j, reason)

    while global_step < total_timesteps and selector.available().any():
        selector.set_progress(global_step / total_timesteps)
        i = selector.sample()
        t0 = time.perf_counter()
        failure = None
        try:
            finished, ep_return, ep_len, taken = play(i, global_step, total_timesteps - global_step)
            if finished and not math.isfinite(ep_return):
                failure = AgentFailure(f"non-finite episodic return ({ep_return})")
                failure.steps_taken = taken
        except AgentFailure as e:
            failure = e
        if failure is not None:
            agent_seconds[i] += time.perf_counter() - t0
            global_step += failure.steps_taken
            selector.retire(i)
            logger.log_retired(global_step, i, failure.reason)
            retire_side_failures()
            if after_round is not None and global_step < total_timesteps:
                after_round(global_step, agent_seconds)
            continue
        agent_seconds[i] += time.perf_counter() - t0
        global_step += taken
        retire_side_failures()
        if not finished:
            break
        try:
            r = observe_return(selector, normalizer, i, ep_return)
        except ValueError as e:
            writer.close()
            fail(one_line(e))
        if normalizer.fixed and not range_warned and not normalizer.low <= ep_return <= normalizer.high:
            range_warned = True  # once: the point is the range, not each episode
            logger.warn(f"--return-range {normalizer.low:g} {normalizer.high:g}: agent {i}'s episodic return "
                        f"{ep_return:,.4g} (step {global_step:,}) is outside it, so the selector sees it as "
                        f"{r:g}, like every return beyond that end; widen the range, or leave it out to adapt it")
        logger.log_round(global_step, i, ep_return, ep_len, r)
        if after_round is not None and global_step < total_timesteps:
            after_round(global_step, agent_seconds)
    logger.tick(global_step)
    writer.add_scalar("charts/SPS", logger.sps(global_step), global_step)
    return global_step, agent_seconds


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


def finish_tracking(args: SelectionArgs, summary: dict | None, exit_code: int = 0) -> None:
    """With --track: the summary's figures as the W&B run's summary, then close the W&B run."""
    if not args.track:
        return
    import wandb

    if wandb.run is None:
        return
    if summary is not None:
        # under run/: W&B's TensorBoard sync keeps its own global_step (and _step) in the summary
        figures = {f"run/{key}": summary[key] for key in ("recommended_agent", "recommended_label", "global_step",
                                                          "selector_mean_return_last10", "rounds", "sps", "wall_time_s")}
        figures["run/retired"] = len(summary["retired"])
        figures["run/separated"] = summary["certainty"]["separated"]
        for agent in summary["agents"]:
            figures[f"run/fraction/{agent['index']}"] = agent["fraction"]
        if "eval" in summary:
            figures["eval/mean_return"], figures["eval/std_return"] = summary["eval"]["mean"], summary["eval"]["std"]
        wandb.run.summary.update(figures)
    wandb.finish(exit_code=exit_code)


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


def run_experiment(args: SelectionArgs, agent_specs: list, episode_steps: int | None, make_agent,
                   summary_extra, script: str, link_agents=None, *, saved_policy=None) -> dict:
    """One whole run of a script, around its base agents: selector and normaliser, run folder,
    seeding, the agents, `run_selection` with checkpoints and preemption signals, --save-model,
    --eval-episodes, summary.json. With --resume, everything is first restored from the run's
    checkpoint. Returns the summary.

    `make_agent(i, agent_args, device, video_folder)` builds base agent i, a `BaseAgent`;
    `summary_extra(agents, device)` (or None) gives the script's own summary.json entries.
    docs/your_agent.md states this protocol in full. Raises ConfigurationError on bad input,
    NoAgentLeft when every agent failed and RunStopped on a preemption signal.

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
    del resumed  # the replay memories now live in the agents
    agent_seconds = play_run(run, start_step, agent_seconds)
    return finish_run(run, agent_specs, summary_extra, saved_policy, agent_seconds)


def set_up_run(args: SelectionArgs, agent_specs: list, episode_steps: int | None, make_agent, script: str,
               link_agents) -> tuple[ExperimentRun, dict | None]:
    """The selector and normaliser, the run folder and its writer, the seeds, the agents and the
    logger; with --resume, built from the run's checkpoint, which is returned for `resume_run`
    (None without --resume)."""
    import gymnasium as gym

    import checkpoints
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
        logger.progress_note = sharing.progress_note
    try:
        for i, agent in enumerate(agents):
            missing = [name for name in BASE_AGENT_METHODS if not callable(getattr(agent, name, None))]
            if missing or not hasattr(agent, "steps"):
                fail(f"agent {i} ({labels[i]}) is not a base agent: it lacks {', '.join(missing or ['steps'])} "
                     f"(selection_loop.BaseAgent says what a base agent has)")
        if resumed is None:
            check_round_trip(agents, labels, sharing)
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
                        agents=agents, logger=logger, sharing=sharing, live=live)
    return run, resumed


def check_round_trip(agents: list, labels: list[str], sharing) -> None:
    """Save and restore every agent's checkpoint state once, before training: a state that cannot
    be saved, or that restore() does not take back as it was, is refused now, not at the first
    checkpoint minutes into the run. Restoring a state just taken leaves the agent as it was."""
    import checkpoints

    parts = [(f"agent {i} ({label})", agent) for i, (label, agent) in enumerate(zip(labels, agents))]
    if sharing is not None:
        parts.append(("what the agents share", sharing))
    for name, part in parts:
        try:
            state = part.checkpoint_state()
            saved = checkpoints.round_trip(state)
        except Exception as e:  # noqa: BLE001 - whatever the state holds that cannot be pickled
            fail(f"{name}: its checkpoint_state() cannot be saved ({type(e).__name__}: {one_line(e)}); "
                 f"it must hold arrays, tensors and plain data")
        try:
            part.restore(saved)
            again = part.checkpoint_state()
        except Exception as e:  # noqa: BLE001 - a restore that fails on its own state
            fail(f"{name}: restore() fails on the state its checkpoint_state() gave ({type(e).__name__}: "
                 f"{one_line(e)}), so the run could not be resumed")
        if not checkpoints.same_state(checkpoints.round_trip(again), saved):
            fail(f"{name}: restore() does not take back the state its checkpoint_state() gave, so a resumed run "
                 f"would differ; make restore() set everything checkpoint_state() returns")


def resume_run(run: ExperimentRun, resumed: dict) -> tuple[int, list[float]]:
    """Put the selector, normaliser, agents, what they share and the global RNGs back as the
    checkpoint `resumed` has them; returns the step and the agents' seconds to go on from."""
    import checkpoints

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


def play_run(run: ExperimentRun, start_step: int, agent_seconds: list[float] | None) -> list[float]:
    """`run_selection` from `start_step`, with a checkpoint every --checkpoint-every seconds and
    a clean stop (exit status checkpoints.RESUMABLE_EXIT) on a preemption signal; returns the
    seconds spent inside each agent's episodes."""
    import checkpoints

    args, selector, logger, agents, preemption = run.args, run.selector, run.logger, run.agents, run.preemption
    last_checkpoint = time.monotonic()
    # --keep-checkpoint: a checkpoint at each round boundary once the budget left is under twice the
    # longest round so far, so that the one kept is at the start of the round the budget cut short
    last_boundary, longest_round = start_step, 0

    def write_checkpoint(global_step: int, agent_seconds: list[float]) -> bool:
        nonlocal last_checkpoint
        state = {"global_step": global_step, "agent_seconds": list(agent_seconds), "selector": selector.state_dict(),
                 "normalizer": run.normalizer.state_dict(), "logger": logger.state_dict(),
                 "agents": [retired_state(a) if selector.retired[k] else a.checkpoint_state()
                            for k, a in enumerate(agents)],
                 "rng": checkpoints.global_rng_state()}
        if run.sharing is not None:
            state["sharing"] = run.sharing.checkpoint_state()
        meta = {"script": run.script, "args": run.args_dict, "round": logger.rounds, "global_step": global_step,
                "commit": checkpoints.git_commit(), "written_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
        last_checkpoint = time.monotonic()  # a failed write is tried again one interval later
        try:
            logger.sync()
            size, seconds = checkpoints.save_checkpoint(run.run_dir, state, meta)
        except OSError as e:
            kept = "the previous checkpoint stays" if os.path.exists(os.path.join(run.run_dir, checkpoints.CHECKPOINT_NAME)) \
                else "there is no earlier checkpoint"
            logger.warn(f"checkpoint at step {global_step:,} could not be written ({one_line(e)}); {kept}, "
                        f"and the run goes on (next try in {args.checkpoint_every:g} s)")
            return False
        logger.note(f"checkpoint: round {logger.rounds}, step {global_step:,}, {size / 1e6:.1f} MB in {seconds:.2f} s "
                    f"({size / 1e6 / max(seconds, 1e-9):.0f} MB/s)", seconds=seconds)
        last_checkpoint = time.monotonic()
        return True

    def retired_state(agent):
        # A retired agent never plays again, but its counters still go into summary.json; its
        # env may be what broke, and then there is nothing to keep.
        try:
            return agent.checkpoint_state()
        except Exception:  # noqa: BLE001
            return None

    def after_round(global_step: int, agent_seconds: list[float]) -> None:
        nonlocal last_boundary, longest_round
        longest_round, last_boundary = max(longest_round, global_step - last_boundary), global_step
        near_end = args.keep_checkpoint and args.total_timesteps - global_step < 2 * longest_round
        due = near_end or (args.checkpoint_every > 0 and time.monotonic() - last_checkpoint >= args.checkpoint_every)
        written = (due or preemption.requested) and write_checkpoint(global_step, agent_seconds)
        if preemption.requested:
            stop(f"stopped by {preemption.signal_name} after round {logger.rounds} (step {global_step:,}); "
                 f"{'checkpoint written' if written else 'no new checkpoint could be written'}")

    def stop(message: str) -> None:
        logger.note(message)
        run.writer.close()
        finish_tracking(args, None, exit_code=checkpoints.RESUMABLE_EXIT)
        logger.close_rounds()
        if os.path.exists(os.path.join(run.run_dir, checkpoints.CHECKPOINT_NAME)):
            message += f"; continue with --resume {run.run_dir}"
        raise RunStopped(f"{message} (exit status {RESUMABLE_EXIT})")

    try:
        signal_at_step = checkpoints.SignalAtStep.from_environment()
    except checkpoints.CheckpointError as e:
        fail(str(e))

    def tick(step: int) -> None:
        logger.tick(step)
        signal_at_step.check(step)
        preemption.check()

    def play(i: int, global_step: int, steps_left: int):
        signal_at_step.check(global_step)
        run.live[:] = selector.in_play()
        steps_before = agents[i].steps
        try:
            return agents[i].play_round(global_step, steps_left, run.writer, tick)
        except AgentFailure as failure:
            failure.steps_taken = agents[i].steps - steps_before
            raise

    if preemption.requested:
        stop(f"stopped by {preemption.signal_name} before the first round of this start; "
             f"{'the checkpoint is as it was' if args.resume is not None else 'no checkpoint was written'}")
    try:
        _, agent_seconds = run_selection(selector, run.normalizer, logger, args.total_timesteps, play,
                                         start_step=start_step, agent_seconds=agent_seconds, after_round=after_round,
                                         side_failures=None if run.sharing is None else run.sharing.failures)
    except checkpoints.EpisodeDropped:
        last = os.path.join(run.run_dir, checkpoints.CHECKPOINT_NAME)
        kept = (f"the last checkpoint ({checkpoints.describe_checkpoint(last)}) stays" if os.path.exists(last)
                else "no checkpoint was written yet, so a resumption starts the run again")
        stop(f"stopped by {preemption.signal_name}: the episode in progress did not end within --preempt-grace "
             f"{args.preempt_grace:g} s and was dropped; {kept}")
    preemption.restore()
    return agent_seconds


def finish_run(run: ExperimentRun, agent_specs: list, summary_extra, saved_policy, agent_seconds: list[float]) -> dict:
    """The end of a run: --save-model, --eval-episodes, summary.json, the envs closed and the
    checkpoints removed; exits with NO_AGENT_LEFT_EXIT when every agent failed. Returns the summary."""
    import checkpoints
    from run_logging import eval_seed, evaluate, save_agents

    args, selector, logger, agents, labels = run.args, run.selector, run.logger, run.agents, run.labels
    if args.save_model:
        save_agents(run.run_dir, run.args_dict, agents, selector, labels, args.exp_name, run.script)
    extra = {"env_id": args.env_id, "agent_overrides": [overrides for _, overrides, _ in agent_specs],
             "device": str(run.device), **(summary_extra(agents, run.device) if summary_extra is not None else {})}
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
    finish_tracking(args, summary)
    if not selector.available().any():
        reasons = "; ".join(f"agent {r['agent']} ({r['label']}) at step {r['step']:,}: {r['reason']}"
                            for r in summary["retired"])
        raise NoAgentLeft(f"no agent left to play after step {summary['global_step']:,} ({reasons}); summary.json "
                          f"and TensorBoard in {run.run_dir} are complete (exit status {NO_AGENT_LEFT_EXIT})", summary)
    return summary
