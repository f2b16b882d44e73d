"""What makes ppo_mujoco_modsel.py fast on a CPU, with the same numbers as CleanRL's code.

- `NumpyPPOLearner`: CleanRL's minibatch step (clipped surrogate, clipped value loss, entropy
  bonus, per-minibatch advantage normalisation, global grad-norm clipping, torch's Adam with eps
  1e-5) in float32 numpy, the backward pass of the two MLPs (tanh or ReLU) written out. For 64-unit
  networks and 64-sample minibatches torch's per-op and autograd overhead dominates, so this is
  what runs on a CPU by default; the script's `TorchPPOLearner` is the reference, and runs on
  CUDA or with --no-numpy-update. tests/test_ppo_mujoco.py checks that both give the same
  gradients and parameters under every loss flag: an edit to one loss must be made in both.
- The KL-adaptive step size rule (`kl_adaptive_lr`, `gaussian_kl`), which both learners use.
- gymnasium's ClipAction, NormalizeObservation and NormalizeReward with their single-sample
  work written out: the same operations in the same order, so bit-identical (tested).
- The set-up done on import, before numpy and mujoco are (the script imports this module
  first): one BLAS thread, EGL rendering without a display, each distinct MuJoCo warning printed
  once instead of once per agent, and gymnasium's "is out of date" warning for the v4 tasks
  silenced (they are the paper's choice; the warning would break the one-line error contract).
"""

from __future__ import annotations

import ctypes.util
import math
import os
import sys
import warnings

# One BLAS thread: the matrices are tiny, and several runs often share the CPU cores.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# Videos without a display: MuJoCo's default GLFW needs one, EGL renders off-screen. It must be
# chosen before mujoco is imported, and only where libEGL exists (else the import would fail).
if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
    os.environ["MUJOCO_GL"] = "egl"

# MuJoCo's compiler prints a deprecation warning every time an old (v4) model is
# loaded; show each distinct MuJoCo warning once instead of once per agent.
try:  # pragma: no cover - depends on the mujoco build
    import mujoco

    _seen_mujoco_warnings: set[str] = set()
    _mujoco_quiet = [False]  # True while check_env probes the env: its warnings come again later

    def _mujoco_warning_once(msg: str) -> None:
        if not _mujoco_quiet[0] and msg not in _seen_mujoco_warnings:
            _seen_mujoco_warnings.add(msg)
            print(f"mujoco warning: {msg.strip()}", file=sys.stderr)

    mujoco.set_mju_user_warning(_mujoco_warning_once)
except Exception:  # noqa: BLE001 - a missing mujoco is reported when the env is made
    _mujoco_quiet = [False]

import gymnasium as gym  # noqa: E402

# after gymnasium's import, whose own filter for its deprecation warnings would come first
warnings.filterwarnings("ignore", message=r".*is out of date.*")
import numpy as np  # noqa: E402
import torch  # noqa: E402

LOG_2PI = math.log(2.0 * math.pi)
# The surrogate's log-ratio is capped here before exp. On its own rollout a policy's ratios stay
# near 1; on another policy's (--share-rollouts) an action can be e^100 times likelier under this
# one, and exp would overflow float32. A ratio past e^20 lies far outside any trust region, where
# PPO's clip (advantage > 0) and the dual clip (advantage < 0) already give it no gradient.
LOG_RATIO_CAP = 20.0


def _clip10(x):
    # np.clip(x, -10, 10) without np.clip's Python-level dispatch (same values)
    return np.minimum(np.maximum(x, -10.0), 10.0)


class FastClipAction(gym.wrappers.ClipAction):
    """gymnasium's ClipAction, clipping with two ufunc calls instead of np.clip (same values)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        low, high = env.action_space.low, env.action_space.high
        self.func = lambda action: np.minimum(np.maximum(action, low), high)


def _update_running_mean_one(rms, x) -> None:
    """RunningMeanStd.update(np.array([x])) for one sample: the batch mean is x and its
    variance 0, so the parallel-variance update reduces to these lines, with the same
    operations in the same order (bit-identical results)."""
    delta = x - rms.mean
    count = rms.count
    tot_count = count + 1
    rms.mean = rms.mean + delta * 1 / tot_count
    rms.var = (rms.var * count + np.square(delta) * count * 1 / tot_count) / tot_count
    rms.count = tot_count


class FastNormalizeObservation(gym.wrappers.NormalizeObservation):
    """gymnasium's NormalizeObservation with its single-sample update written out.

    RunningMeanStd.update(np.array([obs])) takes np.mean/np.var of a batch of one, which
    are exactly obs and 0; the parallel-variance update then reduces to the lines below,
    with the same operations in the same order, so the statistics and the output are
    bit-identical to gymnasium's (tests/test_ppo_mujoco.py checks it) at a fraction of
    the cost per step.
    """

    raw = None  # the last observation before normalisation (--share-rollouts reads it)

    def observation(self, observation):
        self.raw = observation
        rms = self.obs_rms
        if self._update_running_mean:
            _update_running_mean_one(rms, np.asarray(observation))
        return np.float32((observation - rms.mean) / np.sqrt(rms.var + self.epsilon))


class FastNormalizeReward(gym.wrappers.NormalizeReward):
    """gymnasium's NormalizeReward with the same single-sample shortcut (bit-identical)."""

    raw_reward = 0.0  # the last reward before scaling (--share-rollouts reads it)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.raw_reward = reward
        self.discounted_reward = self.discounted_reward * self.gamma * (1 - terminated) + float(reward)
        rms = self.return_rms
        if self._update_running_mean:
            _update_running_mean_one(rms, self.discounted_reward[0])
        return obs, reward / np.sqrt(rms.var + self.epsilon), terminated, truncated, info


KL_ADAPTIVE_MIN_LR, KL_ADAPTIVE_MAX_LR = 1e-5, 1e-2
# At an update's first minibatch the policy is the one that collected the batch, and its KL is 0
# in exact arithmetic; float32 products of other shapes leave a residue of order 1e-14, whose sign
# and size depend on the CPU's kernels. Below this floor a KL is that residue, not a move.
KL_ROUNDING_FLOOR = 1e-10


def kl_adaptive_lr(lr: float, kl: float, desired_kl: float) -> float:
    """rsl_rl's adaptive schedule: one minibatch's KL moves the step size by a factor of 1.5; a
    KL under KL_ROUNDING_FLOOR counts as no move, and leaves the rate as it is."""
    if kl > 2.0 * desired_kl:
        return max(KL_ADAPTIVE_MIN_LR, lr / 1.5)
    if KL_ROUNDING_FLOOR <= kl < desired_kl / 2.0:
        return min(KL_ADAPTIVE_MAX_LR, lr * 1.5)
    return lr


def gaussian_kl(old_mu, old_logstd, mu, logstd) -> float:
    """Mean over the samples of KL(old || new) between diagonal Gaussians, summed over actions."""
    old_mu, mu = np.asarray(old_mu, np.float64), np.asarray(mu, np.float64)
    old_logstd, logstd = np.asarray(old_logstd, np.float64), np.asarray(logstd, np.float64)
    inv_var = np.exp(-2.0 * logstd)
    per_dim = logstd - old_logstd + 0.5 * np.exp(2.0 * old_logstd) * inv_var - 0.5
    return float(per_dim.sum() + 0.5 * (np.square(old_mu - mu) * inv_var).sum(1).mean())


def relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, np.float32(0.0))


# each hidden activation, and its derivative written in terms of its output h
HIDDEN_ACTIVATIONS = {"tanh": np.tanh, "relu": relu}
_DERIVATIVES = {"tanh": lambda h: 1 - np.square(h), "relu": lambda h: h > 0}


def next_state_values(values, boot_values, terminated, truncated) -> np.ndarray:
    """V of the state after each transition of a rollout. `boot_values` are V at the truncated
    steps' final observations, then V after the rollout's last step. On time-limit truncation
    this bootstraps from V(final observation) instead of treating it as terminal: this knowingly
    differs from CleanRL, which treats truncation like termination."""
    next_v = np.empty(len(values), dtype=np.float64)
    next_v[:-1] = values[1:]
    next_v[-1] = boot_values[-1]  # the episode goes on past the buffer (or ended right here)
    next_v[np.flatnonzero(truncated & ~terminated)] = boot_values[:-1]
    next_v[terminated] = 0.0
    return next_v


class NumpyPPOLearner:
    """CleanRL's Agent and Adam in float32 numpy; all parameters live in one flat vector."""

    # (name, torch state_dict key, transpose?) in CleanRL's Agent parameter order
    _LAYOUT = [
        ("V1", "critic.0.weight", True), ("c1", "critic.0.bias", False),
        ("V2", "critic.2.weight", True), ("c2", "critic.2.bias", False),
        ("V3", "critic.4.weight", True), ("c3", "critic.4.bias", False),
        ("W1", "actor_mean.0.weight", True), ("b1", "actor_mean.0.bias", False),
        ("W2", "actor_mean.2.weight", True), ("b2", "actor_mean.2.bias", False),
        ("W3", "actor_mean.4.weight", True), ("b3", "actor_mean.4.bias", False),
        ("logstd", "actor_logstd", False),
    ]

    def __init__(self, net: torch.nn.Module, lr: float, args):
        """`net`: the script's Agent, whose parameters are copied; `args`: the agent's own flags."""
        self.args = args
        self._f, self._df = HIDDEN_ACTIVATIONS[args.activation], _DERIVATIVES[args.activation]
        sd = {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}
        arrays = []
        for name, key, transpose in self._LAYOUT:
            a = sd[key].T if transpose else sd[key]
            if name == "logstd":
                a = a.reshape(-1)
            arrays.append(np.ascontiguousarray(a, dtype=np.float32))
        size = sum(a.size for a in arrays)
        self.theta = np.zeros(size, dtype=np.float32)
        self.grad = np.zeros(size, dtype=np.float32)
        self.p, self.g = {}, {}
        off = 0
        for (name, _, _), a in zip(self._LAYOUT, arrays):
            self.p[name] = self.theta[off : off + a.size].reshape(a.shape)
            self.g[name] = self.grad[off : off + a.size].reshape(a.shape)
            self.p[name][...] = a
            off += a.size
        # Adam state (torch.optim.Adam, no weight decay, no amsgrad)
        self.lr = lr
        self.beta1, self.beta2, self.eps = 0.9, 0.999, 1e-5
        self.exp_avg = np.zeros_like(self.theta)
        self.exp_avg_sq = np.zeros_like(self.theta)
        self.adam_step = 0
        self._tmp = np.zeros_like(self.theta)

    # numpy views used for acting (they are the live parameters: no sync needed)
    def actor_arrays(self):
        p = self.p
        return [p["W1"], p["W2"], p["W3"]], [p["b1"], p["b2"], p["b3"]], p["logstd"]

    def set_lr(self, lr: float) -> None:
        self.lr = lr

    def parameters(self) -> list:
        return [self.theta]

    def value(self, x: np.ndarray) -> np.ndarray:
        p, f = self.p, self._f
        g1 = f(x @ p["V1"] + p["c1"])
        g2 = f(g1 @ p["V2"] + p["c2"])
        return (g2 @ p["V3"])[:, 0] + p["c3"][0]

    def actor_mean(self, x: np.ndarray) -> np.ndarray:
        p, f = self.p, self._f
        h1 = f(x @ p["W1"] + p["b1"])
        h2 = f(h1 @ p["W2"] + p["b2"])
        return h2 @ p["W3"] + p["b3"]

    def logprob(self, x: np.ndarray, a: np.ndarray) -> np.ndarray:
        p = self.p
        z = (a - self.actor_mean(x)) * np.exp(-p["logstd"])
        return (-0.5 * np.square(z) - p["logstd"] - np.float32(0.5 * LOG_2PI)).sum(1)

    def begin_update(self, obs, actions, logprobs, advantages, returns, values, norm_adv: bool | None = None,
                     dual_clip: float | None = None, desired_kl: float | None = None):
        """One update's batch; `norm_adv` (default: the flag) normalises each minibatch's advantages;
        `dual_clip` c bounds a negative-advantage sample's loss at -c A (Ye et al. 2020);
        `desired_kl` adapts the step size before every minibatch's step (kl_adaptive_lr)."""
        self.batch = (obs, actions, logprobs, advantages, returns, values)
        self.norm_adv = self.args.norm_adv if norm_adv is None else norm_adv
        self.dual_clip = dual_clip
        self.desired_kl = desired_kl
        if desired_kl is not None:  # the batch was collected by the parameters as they are now
            self.old_mu, self.old_logstd = self.actor_mean(obs), self.p["logstd"].copy()

    def train_minibatch(self, idx: np.ndarray, want_kl: bool = True) -> dict:
        args, p, g = self.args, self.p, self.g
        obs, actions, b_logp, b_adv, b_ret, b_val = self.batch
        x, a = obs[idx], actions[idx]
        B = x.shape[0]
        eps_c = args.clip_coef
        f = self._f
        # ---- forward (actor)
        h1 = f(x @ p["W1"] + p["b1"])
        h2 = f(h1 @ p["W2"] + p["b2"])
        mu = h2 @ p["W3"] + p["b3"]
        logstd = p["logstd"]
        inv_std = np.exp(-logstd)
        z = (a - mu) * inv_std
        newlogprob = (-0.5 * np.square(z) - logstd - np.float32(0.5 * LOG_2PI)).sum(1)
        entropy = np.float32(0.5 + 0.5 * LOG_2PI) + logstd  # per dimension, same for every sample
        # ---- forward (critic)
        g1 = f(x @ p["V1"] + p["c1"])
        g2 = f(g1 @ p["V2"] + p["c2"])
        newvalue = (g2 @ p["V3"])[:, 0] + p["c3"][0]
        # ---- policy loss  (np.add.reduce instead of .mean(): numpy's mean has a Python-level
        # overhead that adds up over the update's hundreds of minibatches)
        inv_b = np.float32(1.0 / B)
        logratio = newlogprob - b_logp[idx]
        ratio = np.exp(np.minimum(logratio, np.float32(LOG_RATIO_CAP)))
        clipfrac = np.count_nonzero(np.abs(ratio - 1.0) > eps_c) / B
        if self.desired_kl is not None:
            kl = gaussian_kl(self.old_mu[idx], self.old_logstd, mu, logstd)
            self.lr = kl_adaptive_lr(self.lr, kl, self.desired_kl)
        if want_kl:
            old_approx_kl = float(-np.add.reduce(logratio) * inv_b)
            approx_kl = float(np.add.reduce((ratio - 1) - logratio) * inv_b)
        else:
            old_approx_kl = approx_kl = float("nan")
        mb_adv = b_adv[idx]
        if self.norm_adv:
            centred = mb_adv - np.add.reduce(mb_adv) * inv_b
            std = np.sqrt(np.dot(centred, centred) / np.float32(B - 1))  # torch's unbiased std
            mb_adv = centred / (std + np.float32(1e-8))
        lo, hi = np.float32(1 - eps_c), np.float32(1 + eps_c)
        clipped = np.clip(ratio, lo, hi)
        pg1, pg2 = -mb_adv * ratio, -mb_adv * clipped
        pg = np.maximum(pg1, pg2)
        # d/d ratio of mean(max(pg1, pg2)); torch's maximum splits ties evenly and
        # clamp passes the gradient where lo <= ratio <= hi
        w1 = (pg1 > pg2) + np.float32(0.5) * (pg1 == pg2)
        inside = (ratio >= lo) & (ratio <= hi)
        d_ratio = (-mb_adv) * (w1 + (1 - w1) * inside) * inv_b
        if self.dual_clip is not None:
            bound = np.float32(-self.dual_clip) * mb_adv
            capped = (mb_adv < 0) & (pg > bound)
            pg = np.where(capped, bound, pg)
            d_ratio[capped] = 0.0
        pg_loss = float(np.add.reduce(pg) * inv_b)
        d_logp = d_ratio * ratio
        past_cap = logratio > LOG_RATIO_CAP
        if past_cap.any():  # as torch's clamp: no gradient through a capped ratio
            d_logp[past_cap] = 0.0
        v_loss, d_v = self._value_loss(newvalue, b_ret[idx], b_val[idx])
        # ---- backward (actor)
        d_mu = (d_logp[:, None] * z) * inv_std
        g["logstd"][...] = d_logp @ (np.square(z) - 1) - np.float32(args.ent_coef)
        np.matmul(h2.T, d_mu, out=g["W3"])
        np.add.reduce(d_mu, axis=0, out=g["b3"])
        self._hidden_backward(d_mu, x, h1, h2, ("W1", "b1", "W2", "b2", "W3"))
        # ---- backward (critic)
        d_v = d_v[:, None].astype(np.float32, copy=False)
        np.matmul(g2.T, d_v, out=g["V3"])
        g["c3"][0] = np.add.reduce(d_v[:, 0])
        self._hidden_backward(d_v, x, g1, g2, ("V1", "c1", "V2", "c2", "V3"))
        self._clip_and_step()
        return {
            "pg_loss": pg_loss, "v_loss": v_loss, "entropy": float(entropy.sum()),
            "old_approx_kl": old_approx_kl, "approx_kl": approx_kl, "clipfrac": clipfrac,
        }

    def _value_loss(self, newvalue, mb_ret, mb_val) -> tuple[float, np.ndarray]:
        """The value loss (clipped with --clip-vloss) and its gradient in each sample's value,
        with vf_coef in it."""
        args, eps_c = self.args, self.args.clip_coef
        B = len(newvalue)
        inv_b = np.float32(1.0 / B)
        if args.clip_vloss:
            diff = newvalue - mb_val
            v_clipped = mb_val + np.clip(diff, -eps_c, eps_c)
            vu, vc = np.square(newvalue - mb_ret), np.square(v_clipped - mb_ret)
            v_loss = 0.5 * float(np.add.reduce(np.maximum(vu, vc)) * inv_b)
            wu = (vu > vc) + np.float32(0.5) * (vu == vc)
            inside_v = (diff >= -eps_c) & (diff <= eps_c)
            d_v = (wu * (newvalue - mb_ret) + (1 - wu) * inside_v * (v_clipped - mb_ret)) * np.float32(args.vf_coef / B)
        else:
            v_loss = 0.5 * float(np.add.reduce(np.square(newvalue - mb_ret)) * inv_b)
            d_v = (newvalue - mb_ret) * np.float32(args.vf_coef / B)
        return v_loss, d_v

    def _clip_and_step(self) -> None:
        """torch's clip_grad_norm_ then Adam's step, on the flat gradient and parameter vectors."""
        grad, tmp = self.grad, self._tmp
        total_norm = float(np.sqrt(np.dot(grad, grad)))
        coef = self.args.max_grad_norm / (total_norm + 1e-6)
        if coef < 1.0:
            grad *= np.float32(coef)
        self.adam_step += 1
        beta1, beta2 = self.beta1, self.beta2
        m, v = self.exp_avg, self.exp_avg_sq
        m += np.float32(1 - beta1) * (grad - m)  # lerp, as torch
        v *= np.float32(beta2)
        np.multiply(grad, grad, out=tmp)
        tmp *= np.float32(1 - beta2)
        v += tmp
        bias_correction1 = 1 - beta1**self.adam_step
        bias_correction2 = 1 - beta2**self.adam_step
        step_size = self.lr / bias_correction1
        np.sqrt(v, out=tmp)
        tmp *= np.float32(1.0 / math.sqrt(bias_correction2))
        tmp += np.float32(self.eps)
        np.divide(m, tmp, out=tmp)
        tmp *= np.float32(step_size)
        self.theta -= tmp

    def _hidden_backward(self, d_out, x, h1, h2, names) -> None:
        """The gradients of one MLP's two hidden layers, from d_out at its output layer."""
        w1, b1, w2, b2, w3 = names
        p, g, df = self.p, self.g, self._df
        d = (d_out @ p[w3].T) * df(h2)
        np.matmul(h1.T, d, out=g[w2])
        np.add.reduce(d, axis=0, out=g[b2])
        d = (d @ p[w2].T) * df(h1)
        np.matmul(x.T, d, out=g[w1])
        np.add.reduce(d, axis=0, out=g[b1])

    def torch_state_dict(self) -> dict:
        out = {}
        for name, key, transpose in self._LAYOUT:
            a = self.p[name].T if transpose else self.p[name]
            if name == "logstd":
                a = a.reshape(1, -1)
            out[key] = torch.from_numpy(np.ascontiguousarray(a).copy())
        return out

    def optimizer_state(self) -> dict:
        return {"step": self.adam_step, "exp_avg": self.exp_avg.copy(), "exp_avg_sq": self.exp_avg_sq.copy(), "lr": self.lr}

    def checkpoint_state(self) -> dict:
        return {"theta": self.theta, **self.optimizer_state()}

    def restore(self, state: dict) -> None:
        self.theta[...] = state["theta"]  # in place: self.p holds views of it
        self.exp_avg[...], self.exp_avg_sq[...] = state["exp_avg"], state["exp_avg_sq"]
        self.adam_step, self.lr = int(state["step"]), float(state["lr"])
