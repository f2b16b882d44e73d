"""Checkpoints of a whole selection run, resuming one, and stopping on a preemption signal.

Both experiment scripts use this module the same way (see `selection_loop.run_experiment`):

- `save_checkpoint` writes, at a round boundary, everything the continuation needs into the
  run folder: selector, normaliser, logger counters, every agent whole (its networks,
  optimizer, wrapper statistics, rollout buffer or replay memory, counters, generators and
  its env's generators) and the process's global RNGs;
- `load_checkpoint` reads it back and checks it;
- `resumed_args` rebuilds a run's arguments from its checkpoint for `--resume RUN_DIR`;
- `Preemption` turns SIGTERM / SIGUSR1 into "finish this episode, checkpoint, exit 75".

The file format is plain: the state is pickled with protocol 5, whose out-of-band buffers
let every large numpy array (a replay memory's frames) go to the file as raw bytes, without
copying it into a pickle. Layout, all integers little-endian:

    MAGIC | pickled state (arrays left out) | raw buffer 0 | raw buffer 1 | ...
          | pickled table | table length (8 bytes) | END_MAGIC

The table holds the format version, a `meta` dict (script, arguments, round, step) that
`read_meta` returns without reading the rest, and the offset, length and CRC-32 of the state
and of each buffer. A file cut short has no END_MAGIC; a damaged byte fails its CRC.

Writes are atomic: the new file is written beside the old one, fsynced and renamed over it,
and the checkpoint before it stays as `checkpoint.prev.ckpt` (a hard link, so that at every
instant `checkpoint.ckpt` is a whole file).
"""

from __future__ import annotations

import functools
import os
import pickle
import random
import signal
import struct
import sys
import time
import zlib

import numpy as np

FORMAT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.ckpt"
PREVIOUS_NAME = "checkpoint.prev.ckpt"
# sysexits' EX_TEMPFAIL: the run stopped on a signal, wrote a checkpoint, and can be resumed.
RESUMABLE_EXIT = 75
MAGIC = b"MODSEL-CKPT\n"
END_MAGIC = b"MODSEL-END\n"
# The run-level flags that --resume accepts with a new value: they change how the run is
# executed, shown or saved, not what it computes.
HARMLESS_ON_RESUME = ("progress", "torch_threads", "learner_threads", "checkpoint_every", "preempt_grace", "save_model",
                      "runs_dir", "run_name", "resume", "eval_episodes", "keep_checkpoint")


class CheckpointError(Exception):
    """A checkpoint that cannot be used; the message says why, on one line."""


# ---------------------------------------------------------------------------------------
# the file


def _crc(buffer) -> int:
    return zlib.crc32(buffer) & 0xFFFFFFFF


def _fsync_dir(folder: str) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_checkpoint(run_dir: str, state: dict, meta: dict) -> tuple[int, float]:
    """Write `state` (and `meta`, readable alone) as run_dir/checkpoint.ckpt, atomically.

    The previous checkpoint, if any, stays as checkpoint.prev.ckpt. Returns (bytes written,
    seconds spent). On an OSError (disk full, permissions) the existing checkpoint is untouched,
    the partial file is removed, and the error is raised.
    """
    t0 = time.perf_counter()
    path = os.path.join(run_dir, CHECKPOINT_NAME)
    tmp = path + ".tmp"
    buffers: list[pickle.PickleBuffer] = []
    body = pickle.dumps(_to_plain(state), protocol=5, buffer_callback=buffers.append)
    entries = []
    try:
        with open(tmp, "wb") as f:
            f.write(MAGIC)
            entries.append((f.tell(), len(body), _crc(body)))
            f.write(body)
            for buffer in buffers:
                raw = buffer.raw()
                entries.append((f.tell(), raw.nbytes, _crc(raw)))
                f.write(raw)
            table = pickle.dumps({"format_version": FORMAT_VERSION, "meta": meta, "entries": entries}, protocol=5)
            f.write(table)
            f.write(struct.pack("<Q", len(table)))
            f.write(END_MAGIC)
            f.flush()
            os.fsync(f.fileno())
            size = f.tell()
    except OSError:
        # disk full, permissions...: the last whole checkpoint stays as it is, and no half file is left
        if os.path.isfile(tmp):
            os.remove(tmp)
        raise
    previous = os.path.join(run_dir, PREVIOUS_NAME)
    if os.path.exists(path):
        link = previous + ".tmp"
        if os.path.lexists(link):
            os.remove(link)
        os.link(path, link)
        os.replace(link, previous)
    os.replace(tmp, path)
    _fsync_dir(run_dir)
    return size, time.perf_counter() - t0


def round_trip(state: dict) -> dict:
    """`state` as `load_checkpoint` would give it back after `save_checkpoint`, in memory."""
    return _from_plain(pickle.loads(pickle.dumps(_to_plain(state), protocol=5)))


def same_state(a, b) -> bool:
    """Whether two checkpoint states hold the same values (arrays and tensors element by element,
    NaN equal to NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same_state(x, y) for x, y in zip(a, b))
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    if hasattr(b, "detach"):
        b = b.detach().cpu().numpy()
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return type(a) is type(b) and a == b


def _read_table(f, path: str) -> dict:
    size = os.fstat(f.fileno()).st_size
    tail = len(END_MAGIC) + 8
    if size < len(MAGIC) + tail:
        raise CheckpointError(f"{path} is damaged: {size} bytes, too short to be a checkpoint")
    if f.read(len(MAGIC)) != MAGIC:
        raise CheckpointError(f"{path} is not a checkpoint of these scripts (unknown header)")
    f.seek(size - tail)
    (table_len,) = struct.unpack("<Q", f.read(8))
    if f.read(len(END_MAGIC)) != END_MAGIC or table_len > size - tail - len(MAGIC):
        raise CheckpointError(f"{path} is damaged: it has no end marker, so it was cut short ({size} bytes)")
    f.seek(size - tail - table_len)
    try:
        table = pickle.loads(f.read(table_len))
    except Exception as e:  # noqa: BLE001 - any failure here means a damaged table
        raise CheckpointError(f"{path} is damaged: its table does not read ({type(e).__name__})") from None
    if not isinstance(table, dict):
        table = {}
    if table.get("format_version") != FORMAT_VERSION:
        commit = (table.get("meta") or {}).get("commit", "unknown")
        raise CheckpointError(f"{path} has checkpoint format version {table.get('format_version')}, and this code "
                              f"reads version {FORMAT_VERSION}; resume it with the code that wrote it (commit {commit})")
    return table


def read_meta(path: str) -> dict:
    """The `meta` dict of a checkpoint, read without the (possibly large) state."""
    try:
        with open(path, "rb") as f:
            return _read_table(f, path)["meta"]
    except OSError as e:
        raise CheckpointError(f"cannot read {path}: {e.strerror or e}") from None


def load_checkpoint(path: str) -> tuple[dict, dict]:
    """(state, meta) of a checkpoint, every part checked against its CRC-32."""
    try:
        with open(path, "rb") as f:
            table = _read_table(f, path)
            parts = []
            for k, (offset, length, crc) in enumerate(table["entries"]):
                f.seek(offset)
                part = bytearray(length)
                if f.readinto(part) != length or _crc(part) != crc:
                    what = "its state" if k == 0 else f"array {k - 1}"
                    raise CheckpointError(f"{path} is damaged: {what} fails its checksum")
                parts.append(part)
    except OSError as e:
        raise CheckpointError(f"cannot read {path}: {e.strerror or e}") from None
    try:
        state = pickle.loads(parts[0], buffers=parts[1:])
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"{path} is damaged: its state does not read ({type(e).__name__})") from None
    return _from_plain(state), table["meta"]


def describe_checkpoint(path: str) -> str:
    """'round R, step S' of an intact checkpoint's table, or why it cannot be used."""
    try:
        meta = read_meta(path)
    except CheckpointError as e:
        return str(e)
    return f"round {meta['round']}, step {meta['global_step']:,}"


def set_finished_run_aside(run_dir: str) -> str | None:
    """Before a finished run (kept with --keep-checkpoint) goes on to a larger budget: its summary,
    evaluations and saved agents move into run_dir/finished_<steps>/, with a copy of its
    rounds.csv, so that nothing the finished run wrote is lost. Returns that folder, or None for
    a run that had not finished."""
    import json
    import shutil

    summary = os.path.join(run_dir, "summary.json")
    if not os.path.exists(summary):
        return None
    try:
        with open(summary) as f:
            steps = int(json.load(f)["global_step"])
    except (OSError, ValueError, KeyError, TypeError):
        steps = int(time.time())  # an unreadable summary still moves, under a name of its own
    aside = os.path.join(run_dir, f"finished_{steps}")
    os.makedirs(aside, exist_ok=True)
    shutil.copy2(os.path.join(run_dir, "rounds.csv"), os.path.join(aside, "rounds.csv"))
    for name in sorted(os.listdir(run_dir)):
        if name in ("summary.json", "eval.json", "evals") or name.endswith(".cleanrl_model"):
            os.replace(os.path.join(run_dir, name), os.path.join(aside, name))
    return aside


def previous_hint(run_dir: str) -> str:
    """For the refusal of run_dir's checkpoint: the way on from the checkpoint before it when
    that one is whole (every CRC checked), else that the run cannot be resumed."""
    path, previous = os.path.join(run_dir, CHECKPOINT_NAME), os.path.join(run_dir, PREVIOUS_NAME)
    again = "start it again under a new --run-name (its logs so far stay where they are)"
    if not os.path.exists(previous) or (os.path.exists(path) and os.path.samefile(previous, path)):
        return f"; there is no earlier checkpoint to go back to, so the run cannot be resumed: {again}"
    try:
        load_checkpoint(previous)
    except CheckpointError as e:
        return f"; the checkpoint before it is damaged too ({e}), so the run cannot be resumed: {again}"
    return (f"; the checkpoint before it ({describe_checkpoint(previous)}) is intact: to resume from it, "
            f"mv {previous} {path}")


# Tensors travel as numpy arrays (so that large ones go out of band too) and come back as
# CPU tensors; `load_state_dict` moves them to the device.
class _Tensor:
    def __init__(self, array: np.ndarray):
        self.array = array


def _to_plain(value):
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_to_plain(v) for v in value)
    if type(value).__module__.startswith("torch") and hasattr(value, "detach"):
        return _Tensor(value.detach().cpu().contiguous().numpy())
    return value


def _from_plain(value):
    if isinstance(value, dict):
        return {k: _from_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_from_plain(v) for v in value)
    if isinstance(value, _Tensor):
        import torch

        return torch.from_numpy(np.ascontiguousarray(value.array))
    return value


# ---------------------------------------------------------------------------------------
# what a checkpoint holds besides the agents' own state


def global_rng_state() -> dict:
    """Python's, numpy's and torch's global generators (CUDA's too, where present)."""
    import torch

    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_global_rng_state(state: dict) -> None:
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def env_state(env) -> dict:
    """The parts of a gymnasium env that outlive an episode and are not an agent's own
    statistics: the env's and its action space's generators, and RecordVideo's counters
    (so that a resumed run numbers its videos on and overwrites none)."""
    import gymnasium as gym

    state = {"np_random": env.unwrapped.np_random.bit_generator.state,
             "action_space": env.action_space.np_random.bit_generator.state}
    layer = env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, gym.wrappers.RecordVideo):
            state["video"] = {"episode_id": layer.episode_id, "step_id": layer.step_id}
        layer = layer.env
    return state


def restore_env_state(env, state: dict) -> None:
    import gymnasium as gym

    env.unwrapped.np_random.bit_generator.state = state["np_random"]
    env.action_space.np_random.bit_generator.state = state["action_space"]
    layer = env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, gym.wrappers.RecordVideo) and "video" in state:
            layer.episode_id, layer.step_id = state["video"]["episode_id"], state["video"]["step_id"]
        layer = layer.env


def rms_state(rms) -> dict:
    """A gymnasium RunningMeanStd's statistics."""
    return {"mean": np.array(rms.mean), "var": np.array(rms.var), "count": rms.count}


def restore_rms(rms, state: dict) -> None:
    rms.mean, rms.var, rms.count = np.array(state["mean"]), np.array(state["var"]), state["count"]


# ---------------------------------------------------------------------------------------
# --resume


def _given_flags(argv: list[str], field_names: set[str]) -> set[str]:
    """The Args fields named on a command line (`--seed 3`, `--seed=3`, `--no-progress`)."""
    given = set()
    for token in argv:
        if not token.startswith("--") or token == "--":
            continue
        name = token[2:].split("=", 1)[0].replace("-", "_")
        if name not in field_names and name.startswith("no_") and name[3:] in field_names:
            name = name[3:]
        if name in field_names:
            given.add(name)
    return given


def resumed_args(args, argv: list[str] | None, script: str, fail):
    """The arguments of the run in `args.resume`, read from its checkpoint, with the harmless
    flags given on this command line applied. Calls `fail(message)` (which must not return)
    when the folder cannot be resumed or a flag would change the experiment."""
    import dataclasses

    run_dir = args.resume
    path = os.path.join(run_dir, CHECKPOINT_NAME)
    previous = os.path.join(run_dir, PREVIOUS_NAME)
    if not os.path.isdir(run_dir):
        fail(f"--resume {run_dir}: no such run folder")
    finished = os.path.exists(os.path.join(run_dir, "summary.json"))
    if not os.path.exists(path):
        if finished:
            fail(f"--resume {run_dir}: that run finished (summary.json is there) and kept no checkpoint; there is "
                 f"nothing to resume (a run started with --keep-checkpoint can go on to a larger --total-timesteps)")
        if os.path.exists(previous):
            fail(f"--resume {run_dir}: {CHECKPOINT_NAME} is missing but {PREVIOUS_NAME} "
                 f"({describe_checkpoint(previous)}) is there; to resume from it: mv {previous} {path}")
        fail(f"--resume {run_dir}: no checkpoint in that folder (it was stopped before its first one, after "
             f"--checkpoint-every seconds); start the run again instead")
    try:
        meta = read_meta(path)
    except CheckpointError as e:
        fail(f"--resume: {e}{previous_hint(run_dir)}; nothing was changed")
    if meta.get("script") != script:
        fail(f"--resume {run_dir}: that run was made by {meta.get('script')}.py, not {script}.py")
    recorded = meta["args"]
    fields = {f.name for f in dataclasses.fields(args)}
    missing = sorted(fields - set(recorded) - set(HARMLESS_ON_RESUME))
    if missing:
        fail(f"--resume {run_dir}: the checkpoint has no value for {', '.join(missing)}; resume it with the "
             f"code that wrote it (commit {meta.get('commit', 'unknown')})")
    given = _given_flags(sys.argv[1:] if argv is None else argv, fields)
    # the run goes on in its own folder: a --runs-dir or --run-name naming another is refused
    here = os.path.realpath(run_dir)
    if "runs_dir" in given and os.path.realpath(args.runs_dir) != os.path.dirname(here):
        fail(f"--resume continues the run in {run_dir}, and --runs-dir {args.runs_dir} names another folder; "
             f"drop --runs-dir")
    if "run_name" in given and args.run_name != os.path.basename(here):
        fail(f"--resume continues the run in {run_dir}, and --run-name {args.run_name} names another folder; "
             f"drop --run-name")
    if finished:  # a finished run that kept its checkpoint goes on only to a larger budget
        if "total_timesteps" not in given or not args.total_timesteps > recorded["total_timesteps"]:
            fail(f"--resume {run_dir}: that run finished its {recorded['total_timesteps']:,} steps; to take it "
                 f"further, give --total-timesteps larger than that")
        given = given - {"total_timesteps"}
        recorded = {**recorded, "total_timesteps": args.total_timesteps}
    for name in sorted(given):
        if name in HARMLESS_ON_RESUME:
            continue
        if getattr(args, name) != recorded[name]:
            flag = "--" + name.replace("_", "-")
            fail(f"--resume continues the run as it was started, and {flag} would change it "
                 f"(recorded {recorded[name]!r}, given {getattr(args, name)!r}); drop {flag}, or start a new run. "
                 f"Flags --resume takes: {', '.join('--' + h.replace('_', '-') for h in HARMLESS_ON_RESUME if h != 'resume' and h in fields)}")
    values = {name: recorded[name] for name in fields if name in recorded}
    for name in HARMLESS_ON_RESUME:
        if name in fields and (name in given or name not in values):  # --torch-threads: torch scripts only
            values[name] = getattr(args, name)
    values["resume"] = run_dir
    return dataclasses.replace(args, **values)


# ---------------------------------------------------------------------------------------
# signals


class EpisodeDropped(Exception):
    """Raised inside an episode when a preemption's grace period has run out."""


class Preemption:
    """On SIGTERM or SIGUSR1: let the current episode finish, write a checkpoint and exit
    with RESUMABLE_EXIT. An episode still running `grace_s` seconds after the signal is
    dropped (`check` raises EpisodeDropped): the run then exits without a new checkpoint,
    and resuming it replays the rounds since the last one, with the same result.

    After SIGTERM the grace is at most TERM_GRACE_S: SLURM (on requeue, preemption, scancel
    and at the time limit) sends SIGKILL KillWait seconds after it, 30 by default, and the
    checkpoint must be written before that."""

    SIGNALS = ("SIGTERM", "SIGUSR1")
    TERM_GRACE_S = 20.0

    def __init__(self, grace_s: float):
        self.grace_s = float(grace_s)
        self.signal_name: str | None = None
        self._at = 0.0
        self._grace = self.grace_s
        self._previous = {}
        for name in self.SIGNALS:
            number = getattr(signal, name, None)
            try:
                self._previous[number] = signal.signal(number, self._handle)
            except (TypeError, ValueError):  # no such signal here, or not the main thread
                pass

    def _handle(self, number, frame) -> None:
        if self.signal_name is None:
            self.signal_name = signal.Signals(number).name
            self._at = time.monotonic()
            self._grace = min(self.grace_s, self.TERM_GRACE_S) if number == signal.SIGTERM else self.grace_s

    @property
    def requested(self) -> bool:
        return self.signal_name is not None

    def check(self) -> None:
        """Called every few steps inside an episode: raise EpisodeDropped past the grace."""
        if self.signal_name is not None and time.monotonic() - self._at > self._grace:
            raise EpisodeDropped

    def restore(self) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)


# Tests stop a run at a step they choose, not at a moment the clock chooses: with
# MODSEL_SIGNAL_AT_STEP=SIGNAL@STEP (say SIGSTOP@2500) a run sends itself SIGNAL at its first
# check at or past global step STEP (a round's start, or every 128 steps of an episode), so the
# same command is stopped at the same point on a machine ten times faster or slower. SIGSTOP
# freezes it there for the test to kill or signal from outside.
SIGNAL_AT_STEP_VARIABLE = "MODSEL_SIGNAL_AT_STEP"


class SignalAtStep:
    """The MODSEL_SIGNAL_AT_STEP test hook; `check(step)` is called at every progress check."""

    def __init__(self, spec: str | None):
        self.signal_number, self.step = None, None
        if not spec:
            return
        name, sep, step = spec.partition("@")
        number = getattr(signal, name.strip().upper(), None)
        if not sep or not isinstance(number, signal.Signals) or not step.strip().isdigit():
            raise CheckpointError(f"{SIGNAL_AT_STEP_VARIABLE}={spec!r}: expected SIGNAL@STEP, e.g. SIGKILL@2500")
        self.signal_number, self.step = number, int(step)

    @classmethod
    def from_environment(cls) -> "SignalAtStep":
        return cls(os.environ.get(SIGNAL_AT_STEP_VARIABLE))

    def check(self, step: int) -> None:
        if self.step is not None and step >= self.step:
            self.step = None  # once
            os.kill(os.getpid(), self.signal_number)


@functools.cache
def git_commit() -> str:
    """The commit of the code that writes a checkpoint, for the message that refuses it later
    (looked up once, at a run's first checkpoint)."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=os.path.dirname(os.path.abspath(__file__)),
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def check_round_trip(agents: list, labels: list[str], sharing, fail) -> None:
    """Save and restore every agent's checkpoint state once, before training: a state that cannot
    be saved, or that restore() does not take back as it was, is refused now, not at the first
    checkpoint minutes into the run (`fail(message)` raises the refusal). Restoring a state just
    taken leaves the agent as it was."""
    parts = [(f"agent {i} ({label})", agent) for i, (label, agent) in enumerate(zip(labels, agents))]
    if sharing is not None:
        parts.append(("what the agents share", sharing))
    for name, part in parts:
        try:
            state = part.checkpoint_state()
            saved = round_trip(state)
        except Exception as e:  # noqa: BLE001 - whatever the state holds that cannot be pickled
            fail(f"{name}: its checkpoint_state() cannot be saved ({type(e).__name__}: {_one_line(e)}); "
                 f"it must hold arrays, tensors and plain data")
        try:
            part.restore(saved)
            again = part.checkpoint_state()
        except Exception as e:  # noqa: BLE001 - a restore that fails on its own state
            fail(f"{name}: restore() fails on the state its checkpoint_state() gave ({type(e).__name__}: "
                 f"{_one_line(e)}), so the run could not be resumed")
        if not same_state(round_trip(again), saved):
            fail(f"{name}: restore() does not take back the state its checkpoint_state() gave, so a resumed run "
                 f"would differ; make restore() set everything checkpoint_state() returns")


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__
