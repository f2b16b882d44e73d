"""DQN's replay memory (dqn_atari_modsel.py): a ring of frames (Atari's 84x84 screens, or MinAtar's
C x 10 x 10 grids), each stored once, stacks rebuilt from indices at sampling time; and the memory
preflight, which refuses a --buffer-size that cannot fit before any agent is built."""

from __future__ import annotations

from typing import Optional

import numpy as np

from command_line import fail


class FrameReplayBuffer:
    """Replay memory that stores each frame once (an 84x84 screen; a MinAtar grid with `stack` 1).

    Transition t (absolute index, counted from 0) stores the frame that followed its
    action (`next frame`), the action, the sign-clipped reward, terminated/truncated,
    its learning episode's id and `since` = min(t - first transition of its episode, S), where
    S = `stack` is the number of frames an observation holds (4 on Atari, 1 on MinAtar).
    The first frame of every episode (the reset frame) lives in a small side store.

    With f_u the newest frame of the stack seen before transition u's action:
        f_{t+1} = next frame of t,  f_{t-L} = next frame of t-L-1  if since_t > L,
                                    f_{t-L} = reset frame of t's episode otherwise,
    so obs_t = (f_{t-S+1}, .., f_t) and next_obs_t = (f_{t-S+2}, .., f_{t+1}): exactly the
    stacks of FrameStackObservation, whose padding at an episode start repeats the reset
    frame.  `sample` gathers the S + 1 frames (B, S + 1, *frame) once; `split` gives obs and
    next_obs as views of it.

    The ring holds `capacity` transitions; its frame storage is allocated in chunks as it
    fills.  Transitions whose oldest needed frame was overwritten (at most S, at the
    ring's tail) are never sampled.
    """

    META_BYTES = 1 + 4 + 1 + 1 + 1 + 8  # action, reward, terminated, truncated, since, episode id

    def __init__(self, capacity: int, frame_shape=(84, 84), *, stack: int = 4, rng: np.random.Generator | None = None,
                 chunk_size: int = 1 << 16):
        if capacity < 1:
            raise ValueError(f"buffer capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.frame_shape = tuple(frame_shape)
        self.stack = int(stack)
        # the lag L of each gathered frame f_{t-L}, oldest first, and the slot offset it reads
        self._lags = np.arange(self.stack - 1, -2, -1, dtype=np.int64)
        self._offsets = -self._lags - 1
        self.chunk = int(min(chunk_size, self.capacity))
        self.rng = rng if rng is not None else np.random.default_rng()
        self._chunks: list[np.ndarray] = []
        self._meta_len = 0
        self.actions = np.zeros(0, np.uint8)
        self.rewards = np.zeros(0, np.float32)
        self.terminated = np.zeros(0, bool)
        self.truncated = np.zeros(0, bool)
        self.since = np.zeros(0, np.uint8)
        self.episode = np.zeros(0, np.int64)
        self._resets = np.zeros((16, *self.frame_shape), np.uint8)
        self.head = 0  # absolute index of the next transition
        self.cur_episode = -1
        self._cur_since = 0

    @classmethod
    def bytes_per_transition(cls, frame_shape=(84, 84)) -> int:
        """What a transition costs (frame + metadata), reset frames aside (one per episode)."""
        return int(np.prod(frame_shape)) + cls.META_BYTES

    def __len__(self) -> int:
        return min(self.head, self.capacity)

    @property
    def tail(self) -> int:
        return max(0, self.head - self.capacity)

    @property
    def nbytes(self) -> int:
        meta = sum(a.nbytes for a in (self.actions, self.rewards, self.terminated, self.truncated,
                                      self.since, self.episode))
        return sum(c.nbytes for c in self._chunks) + meta + self._resets.nbytes

    # -- writing -----------------------------------------------------------------------
    def start_episode(self, frame: np.ndarray) -> None:
        """The reset frame of a new learning episode (a new game or a new life)."""
        e = self.cur_episode + 1
        n_res = len(self._resets)
        oldest_live = int(self.episode[self.tail % self.capacity]) if self.head > 0 else e
        if e - n_res >= oldest_live:  # the slot still holds a live episode's frame: grow
            new = np.empty((2 * n_res, *self.frame_shape), np.uint8)
            for old in range(oldest_live, e):
                new[old % (2 * n_res)] = self._resets[old % n_res]
            self._resets = new
        self._resets[e % len(self._resets)] = frame
        self.cur_episode = e
        self._cur_since = 0

    def add(self, next_frame: np.ndarray, action: int, reward: float, terminated: bool, truncated: bool) -> None:
        """The transition from the current stack: `next_frame` is the newest frame after it."""
        if self.cur_episode < 0:
            raise RuntimeError("start_episode() must come before add()")
        p = self.head % self.capacity
        if p >= self._meta_len:
            self._grow_meta(p + 1)
        c, off = divmod(p, self.chunk)
        if c == len(self._chunks):
            size = min(self.chunk, self.capacity - c * self.chunk)
            self._chunks.append(np.empty((size, *self.frame_shape), np.uint8))
        self._chunks[c][off] = next_frame
        self.actions[p] = action
        self.rewards[p] = reward
        self.terminated[p] = terminated
        self.truncated[p] = truncated
        self.since[p] = self._cur_since
        self.episode[p] = self.cur_episode
        self._cur_since = min(self._cur_since + 1, self.stack)
        self.head += 1

    def _grow_meta(self, needed: int) -> None:
        n = min(self.capacity, max(needed, 2 * self._meta_len, 1024))
        for name in ("actions", "rewards", "terminated", "truncated", "since", "episode"):
            old = getattr(self, name)
            new = np.zeros(n, old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)
        self._meta_len = n

    # -- checkpoints ---------------------------------------------------------------------
    _META = ("actions", "rewards", "terminated", "truncated", "since", "episode")

    def state_dict(self) -> dict:
        """The filled part only, as views of the live arrays (nothing is copied here)."""
        n = len(self)
        return {
            "capacity": self.capacity, "chunk": self.chunk, "head": self.head, "cur_episode": self.cur_episode,
            "cur_since": self._cur_since, "rng": self.rng.bit_generator.state, "meta_len": self._meta_len,
            "frames": [c[: min(len(c), n - k * self.chunk)] for k, c in enumerate(self._chunks)],
            "meta": {name: getattr(self, name)[:n] for name in self._META},
            "resets": self._resets,
        }

    def load_state_dict(self, state: dict) -> None:
        if (state["capacity"], state["chunk"]) != (self.capacity, self.chunk):
            raise ValueError(f"replay memory of capacity {state['capacity']} (chunks of {state['chunk']}) cannot "
                             f"load into one of capacity {self.capacity} (chunks of {self.chunk})")
        self._chunks = []
        for k, saved in enumerate(state["frames"]):
            size = min(self.chunk, self.capacity - k * self.chunk)
            if len(saved) == size and saved.flags.writeable and saved.flags.c_contiguous:
                self._chunks.append(saved)  # the loaded array itself: no second copy of the frames
            else:
                chunk = np.empty((size, *self.frame_shape), np.uint8)
                chunk[: len(saved)] = saved
                self._chunks.append(chunk)
        n, self._meta_len = len(state["meta"]["actions"]), int(state["meta_len"])
        for name in self._META:
            saved = state["meta"][name]
            array = np.zeros(self._meta_len, saved.dtype)
            array[:n] = saved
            setattr(self, name, array)
        self._resets = np.array(state["resets"])
        self.head, self.cur_episode, self._cur_since = int(state["head"]), int(state["cur_episode"]), int(state["cur_since"])
        self.rng.bit_generator.state = state["rng"]

    # -- reading -----------------------------------------------------------------------
    def valid(self, t: np.ndarray) -> np.ndarray:
        """Which absolute indices t in [tail, head) have all their frames still stored."""
        since = self.since[t % self.capacity].astype(np.int64)
        return (t >= self.tail) & (t < self.head) & (t - since >= self.tail)

    def sample_indices(self, batch_size: int, rng: np.random.Generator | None = None) -> np.ndarray:
        rng = self.rng if rng is None else rng
        lo, hi = self.tail, self.head
        t = rng.integers(lo, hi, size=batch_size)
        if lo > 0:  # at most `stack` transitions at the tail lack a frame: draw those again
            bad = ~self.valid(t)
            while bad.any():
                t[bad] = rng.integers(lo, hi, size=int(bad.sum()))
                bad = ~self.valid(t)
        return t

    def gather(self, t: np.ndarray) -> np.ndarray:
        """(B, S + 1, *frame) uint8: frames f_{t-S+1} .. f_{t+1} of each transition t."""
        cap, chunk = self.capacity, self.chunk
        t = np.asarray(t, dtype=np.int64)
        p = t % cap
        since = self.since[p]
        # slot of f_{t-L} = next frame of t-L-1, for L = S-1, .., 0, -1
        src = (t[:, None] + self._offsets[None, :]) % cap
        from_reset = since[:, None] <= self._lags[None, :]  # never for L = -1
        src = src.ravel()
        rows = np.flatnonzero(from_reset.ravel())
        src[rows] = 0  # an allocated slot; these rows are overwritten below
        if len(self._chunks) == 1:
            flat = self._chunks[0][src]  # one fancy-index copy (np.take(out=) is much slower)
        else:
            flat = np.empty((len(src), *self.frame_shape), np.uint8)
            chunk_id = src // chunk
            offs = src - chunk_id * chunk
            for c in np.unique(chunk_id):
                m = np.flatnonzero(chunk_id == c)
                flat[m] = self._chunks[c][offs[m]]
        if len(rows):
            ep = self.episode[p[rows // (self.stack + 1)]]
            flat[rows] = self._resets[ep % len(self._resets)]
        return flat.reshape(len(t), self.stack + 1, *self.frame_shape)

    def split(self, frames):
        """(obs, next_obs) of gathered frames (an array or a tensor), as views: stacks of S
        frames (B, S, 84, 84), or with `stack` 1 the frames themselves (B, C, 10, 10)."""
        if self.stack == 1:
            return frames[:, 0], frames[:, 1]
        return frames[:, : self.stack], frames[:, 1:]

    def stacks(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(obs, next_obs) of transitions t."""
        return self.split(self.gather(t))

    def sample(self, batch_size: int, rng: np.random.Generator | None = None):
        """(frames (B, S + 1, *frame) uint8, actions int64, rewards float32, terminated float32),
        drawn with `rng` (default: the memory's own generator)."""
        t = self.sample_indices(batch_size, rng)
        p = t % self.capacity
        return (self.gather(t), self.actions[p].astype(np.int64), self.rewards[p],
                self.terminated[p].astype(np.float32))


def mem_available_bytes() -> Optional[int]:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


MEM_RESERVE_BYTES = 1 << 30  # interpreter, torch, envs, networks


def preflight_memory(buffer_sizes: list[int], total_timesteps: int, frame_shape=(84, 84)) -> int:
    """Worst case of the replay memories, each agent with its own buffer size (all agents' steps
    add up to the budget, so together they never hold more than it); exits with one line if it
    cannot fit."""
    bpt = FrameReplayBuffer.bytes_per_transition(frame_shape)
    transitions = min(sum(min(size, total_timesteps) for size in buffer_sizes), total_timesteps)
    need = transitions * bpt
    avail = mem_available_bytes()
    if avail is None:
        return need
    usable = avail - MEM_RESERVE_BYTES
    if need > usable:
        largest = max(0, usable // (len(buffer_sizes) * bpt))
        fit = f"the largest --buffer-size that fits is {largest:,}" if largest > 0 else "no --buffer-size fits"
        if len(buffer_sizes) > 1:
            fit += " for every agent"
        sizes = " + ".join(f"{size:,}" for size in buffer_sizes)
        fail(
            f"replay memory needs up to {need / 2**30:.1f} GiB (min({sizes}, {total_timesteps:,}) transitions x "
            f"{bpt:,} bytes) but only {avail / 2**30:.1f} GiB is available "
            f"({MEM_RESERVE_BYTES / 2**30:.0f} GiB kept for the rest); {fit}"
        )
    return need
