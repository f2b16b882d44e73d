"""Tests of ppo_mujoco_modsel.py on real MuJoCo, with tiny budgets.

The end-to-end runs go through a subprocess into a temporary --runs-dir and read the
TensorBoard event file and summary.json back; the in-process tests check the pieces that
carry the speed work (numpy learner == torch learner, fast wrappers == gymnasium's) and GAE.
"""

from __future__ import annotations

import copy
import glob
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "ppo_mujoco_modsel.py")

gym = pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")
torch = pytest.importorskip("torch")
ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")

import ppo_command_line  # noqa: E402
import ppo_mujoco_modsel as ppo  # noqa: E402
from model_selectors import make_selector  # noqa: E402

LOSS_TAGS = ["value_loss", "policy_loss", "entropy", "approx_kl", "clipfrac", "explained_variance"]


def run_script(args: list[str], runs_dir, timeout: int = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, SCRIPT, "--runs-dir", str(runs_dir), "--no-progress", "--no-cuda", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=str(runs_dir))


def start_script(args: list[str], runs_dir) -> subprocess.Popen:
    cmd = [sys.executable, SCRIPT, "--runs-dir", str(runs_dir), "--no-progress", "--no-cuda", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(runs_dir))


def load_run(runs_dir):
    dirs = glob.glob(os.path.join(str(runs_dir), "*", ""))
    assert len(dirs) == 1, dirs
    acc = ea.EventAccumulator(dirs[0], size_guidance={ea.SCALARS: 0, ea.TENSORS: 0})
    acc.Reload()
    with open(os.path.join(dirs[0], "summary.json")) as f:
        summary = json.load(f)
    scalars = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
    return dirs[0], scalars, acc.Tags()["tensors"], summary


def values(scalars, tag):
    return [v for _, v in scalars[tag]]


# ----------------------------------------------------------------------------------
# end to end


@pytest.fixture(scope="module")
def three_rate_run(tmp_path_factory):
    """HalfCheetah-v4 (1000-step episodes), 3 rates, d3rb, 5,500 steps: 5 finished episodes
    and a 6th cut short by the budget."""
    runs = tmp_path_factory.mktemp("three_rates")
    proc = run_script(["--env-id", "HalfCheetah-v4", "--no-shared-policy", "--learning-rates", "1e-3", "3e-4", "1e-4",
                       "--num-steps", "256", "--num-minibatches", "4", "--total-timesteps", "5500",
                       "--seed", "3"], runs)
    assert proc.returncode == 0, proc.stderr
    return load_run(runs)


def test_three_rate_run_tags(three_rate_run):
    run_dir, scalars, tensors, summary = three_rate_run
    m = 3
    expected = ["charts/episodic_return", "charts/episodic_length", "selector/agent",
                "selector/normalized_return", "charts/SPS"]
    expected += [f"selector/fraction/{i}" for i in range(m)]
    played = sorted({int(v) for v in values(scalars, "selector/agent")})
    expected += [f"agents/{i}/episodic_return" for i in played]
    stats = make_selector(summary["selector"], m, seed=3).stats()  # the default selector's own statistics
    for key, value in stats.items():
        expected += [f"selector/{key}"] if np.ndim(value) == 0 else [f"selector/{key}/{i}" for i in range(m)]
    updated = [i for i, a in enumerate(summary["agents"]) if a["steps"] >= 256]
    expected += [f"agents/{i}/losses/{name}" for i in updated for name in LOSS_TAGS]
    missing = [t for t in expected if t not in scalars]
    assert not missing, missing
    assert any(t.startswith("hyperparameters") for t in tensors), tensors


def test_three_rate_run_rounds_fractions_updates(three_rate_run):
    run_dir, scalars, _, summary = three_rate_run
    lengths = values(scalars, "charts/episodic_length")
    # HalfCheetah never terminates: every finished episode is 1000 steps; the 6th is cut
    assert lengths == [1000.0] * 5
    assert len(values(scalars, "selector/agent")) == len(values(scalars, "charts/episodic_return")) == 5
    assert summary["rounds"] == 5
    assert summary["global_step"] == 5500
    # the round's global step is where its episode ended
    assert [s for s, _ in scalars["selector/agent"]] == [1000, 2000, 3000, 4000, 5000]
    for step_idx in range(5):
        total = sum(scalars[f"selector/fraction/{i}"][step_idx][1] for i in range(3))
        assert total == pytest.approx(1.0, abs=1e-6)
    steps = [a["steps"] for a in summary["agents"]]
    assert sum(steps) == 5500
    for i, s in enumerate(steps):
        n_updates = s // 256
        assert summary["agent_updates"][i] == n_updates
        tag = f"agents/{i}/losses/value_loss"
        assert len(scalars.get(tag, [])) == n_updates
        if n_updates:
            assert values(scalars, f"agents/{i}/updates")[-1] == n_updates


def test_three_rate_run_summary_agrees_with_events(three_rate_run):
    run_dir, scalars, _, summary = three_rate_run
    agents = [int(v) for v in values(scalars, "selector/agent")]
    returns = values(scalars, "charts/episodic_return")
    assert summary["selector_mean_return_last10"] == pytest.approx(np.mean(returns[-10:]), rel=1e-5)
    for i, a in enumerate(summary["agents"]):
        assert a["rounds"] == agents.count(i)
        assert a["fraction"] == pytest.approx(agents.count(i) / len(agents))
        assert a["fraction"] == pytest.approx(scalars[f"selector/fraction/{i}"][-1][1], abs=1e-6)
        mine = [r for k, r in zip(agents, returns) if k == i]
        if mine:
            assert values(scalars, f"agents/{i}/episodic_return") == pytest.approx(mine, rel=1e-6)
            assert a["mean_return_last10"] == pytest.approx(np.mean(mine[-10:]), rel=1e-5)
        else:
            assert a["mean_return_last10"] is None
    seconds = [a["seconds"] for a in summary["agents"]]
    assert sum(seconds) <= summary["wall_time_s"]
    for a in summary["agents"]:
        assert (a["sps"] is None) == (a["steps"] == 0)
    assert summary["args"]["learning_rates"] == [1e-3, 3e-4, 1e-4]
    assert summary["wall_time_s"] > 0 and summary["sps"] > 0
    assert os.path.basename(os.path.dirname(run_dir)).startswith("HalfCheetah-v4__ppo_mujoco_modsel__trend_halving__3__")


def test_plain_fixed_and_repeatable_runs(tmp_path):
    """One rate (plain PPO), `fixed`, and two identical d3rb runs on Hopper (short,
    terminating episodes: many rounds), all at once."""
    common = ["--num-steps", "128", "--num-minibatches", "4", "--update-epochs", "2", "--no-shared-policy"]
    dirs = {k: tmp_path / k for k in ("plain", "fixed", "rep1", "rep2")}
    for d in dirs.values():
        d.mkdir()
    procs = {
        "plain": start_script(["--learning-rates", "3e-4", "--total-timesteps", "1200", *common], dirs["plain"]),
        "fixed": start_script(["--env-id", "Hopper-v4", "--learning-rates", "1e-3", "1e-4", "--selector", "fixed",
                               "--fixed-agent", "1", "--total-timesteps", "1500", *common], dirs["fixed"]),
    }
    rep = ["--env-id", "Hopper-v4", "--learning-rates", "1e-2", "1e-3", "1e-4", "--total-timesteps", "2000",
           "--seed", "7", *common]
    procs["rep1"] = start_script(rep, dirs["rep1"])
    procs["rep2"] = start_script(rep, dirs["rep2"])
    for k, p in procs.items():
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0, (k, err)

    _, sc, _, summ = load_run(dirs["plain"])
    assert summ["num_agents"] == 1 and summ["rounds"] == 1 and summ["agents"][0]["steps"] == 1200
    assert summ["agent_updates"] == [1200 // 128]
    assert values(sc, "selector/fraction/0") == [1.0]

    _, sc, _, summ = load_run(dirs["fixed"])
    assert set(values(sc, "selector/agent")) == {1.0}
    assert summ["agents"][0]["steps"] == 0 and summ["agents"][0]["rounds"] == 0
    assert summ["agents"][1]["steps"] == 1500 and summ["agents"][1]["fraction"] == 1.0
    assert summ["agent_updates"] == [0, 1500 // 128]
    assert summ["rounds"] == len(values(sc, "charts/episodic_return")) > 1

    _, sc1, _, s1 = load_run(dirs["rep1"])
    _, sc2, _, s2 = load_run(dirs["rep2"])
    assert s1["rounds"] > 10
    assert scalars_equal(sc1, sc2, "selector/agent")
    assert scalars_equal(sc1, sc2, "charts/episodic_return")
    assert scalars_equal(sc1, sc2, "agents/0/losses/value_loss")
    assert [a["steps"] for a in s1["agents"]] == [a["steps"] for a in s2["agents"]]
    # episodes that terminated early show up as rounds shorter than the time limit
    assert min(values(sc1, "charts/episodic_length")) < 1000


def scalars_equal(a, b, tag) -> bool:
    return a[tag] == b[tag]


BAD_INPUTS = [
    (["--selector", "nope"], "unknown selector"),
    (["--learning-rates"], "--learning-rates"),
    (["--learning-rates", "1e-3", "0"], "agent 1 (lr=0): the learning rate must be positive"),
    (["--learning-rates", "-1e-3"], "agent 0 (lr=-0.001): the learning rate must be positive"),
    (["--env-id", "Pusher-v4"], "Pusher-v5"),
    (["--env-id", "NoSuchEnv-v0"], "NoSuchEnv-v0"),
    (["--env-id", "BreakoutNoFrameskip-v4"], "is an Atari game with discrete actions; this script trains PPO on "
                                             "continuous-action envs such as HalfCheetah-v4: run dqn_atari_modsel.py"),
    (["--share-rollouts"], "--share-rollouts shares rollouts between independent agents, and the default "
                           "--shared-policy trains one policy; add --no-shared-policy"),
    (["--agents", "num_steps=512", "num_steps=1024"],
     "--shared-policy (the default): every candidate trains one policy, so num_steps must be the same for all"),
    (["--selector", "ucb", "--selector-window", "5"], "--selector ucb does not take --selector-window"),
    (["--env-id", "CartPole-v1"], "Box"),
    (["--selector", "fixed", "--fixed-agent", "5"], "--fixed-agent"),
    (["--learning-rates", "1e-3", "1e-4", "--selector", "fixed", "--fixed-agent", "-1"], "--fixed-agent"),
]


BAD_INPUTS += [
    (["--agents", "foo=1"], "'foo' is unknown; valid keys: learning_rate"),
    (["--agents", "learning_rate=1e-3", "seed=2"], "'seed' is a run-level setting"),
    (["--agents", "env_id=Hopper-v4"], "--agents entry 0"),
    (["--agents", "ent_coef=lots"], "ent_coef takes a number"),
    (["--agents", "num_steps=2.5"], "num_steps takes an integer"),
    (["--agents", "norm_adv=maybe"], "norm_adv takes True or False"),
    (["--agents", "learning_rate"], "is neither key=value nor a preset"),
    (["--agents", "learning_rate=1e-3,learning_rate=1e-4"], "given twice"),
    (["--agents", "num_steps=100"], "agent 0 (steps=100)"),
    (["--agents", "learning_rate=-1"], "learning rate must be positive"),
    (["--agents", "learning_rate=1e-3", "--learning-rates", "1e-3"], "either --agents or --learning-rates"),
    (["--return-normalization", "zscore"], "minmax, quantile, arrival"),
    # presets: an unknown one names the known ones; one with another network asks for independent agents
    (["--agents", "zoo:Walker2d"], "presets: cleanrl, zoo:HalfCheetah, zoo:Hopper"),
    (["--agents", "learning_rate=1e-4,zoo:Hopper"], "'zoo:Hopper' is neither key=value nor a preset"),
    (["--agents", "zoo:HalfCheetah", "cleanrl"], "add --no-shared-policy for independent agents"),
    (["--agents", "activation=gelu"], "unknown activation 'gelu'; valid: tanh, relu"),
    (["--agents", "log_std_init=inf"], "log_std_init must be finite"),
    (["--log-std-init", "-1"], "every --agents entry sets its own (the default candidates too)"),
    (["--gamma", "1.5"], "gamma must lie in [0, 1], got 1.5"),
    (["--agents", "gae_lambda=-0.1"], "agent 0 (lambda=-0.1): gae_lambda must lie in [0, 1]"),
    (["--agents", "clip_coef=0"], "clip_coef must be positive"),
    (["--max-grad-norm", "nan"], "max_grad_norm must be positive"),
    (["--agents", "ent_coef=-0.01"], "ent_coef must be zero or positive"),
    (["--vf-coef", "inf"], "vf_coef must be zero or positive and finite"),
    (["--target-kl", "0"], "target_kl must be positive"),
]


def _check_one_error_line(stderr: str, needle: str) -> None:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error:") and needle in lines[0], lines[0]
    if needle == "Pusher-v5":
        assert "mujoco<3" in lines[0]


@pytest.mark.parametrize("args, needle", BAD_INPUTS)
def test_bad_inputs_exit_with_one_line(tmp_path, capsys, args, needle):
    with pytest.raises(SystemExit) as exc:
        ppo.main(["--runs-dir", str(tmp_path), "--no-progress", "--total-timesteps", "100", *args])
    assert exc.value.code not in (0, None)
    _check_one_error_line(capsys.readouterr().err, needle)
    assert not os.listdir(tmp_path), "nothing may be written before the inputs are checked"


def test_bad_inputs_in_a_subprocess_print_no_traceback(tmp_path):
    cases = [BAD_INPUTS[0], BAD_INPUTS[4]]  # an unknown selector, Pusher-v4 (the rest: in process, above)
    procs = [start_script(["--total-timesteps", "100", *args], tmp_path) for args, _ in cases]
    for p, (args, needle) in zip(procs, cases):
        out, err = p.communicate(timeout=120)
        assert p.returncode != 0, args
        assert "Traceback" not in out + err
        _check_one_error_line(err, needle)
    assert not os.listdir(tmp_path)


# ----------------------------------------------------------------------------------
# in process


@pytest.mark.parametrize("env_id, steps", [("Humanoid-v4", 300), ("Pusher-v5", 450)])
def test_required_envs_run(tmp_path, env_id, steps):
    summary = ppo.main(["--env-id", env_id, "--no-shared-policy", "--learning-rates", "1e-3", "1e-4",
                        "--total-timesteps", str(steps),
                        "--num-steps", "64", "--num-minibatches", "2", "--update-epochs", "1",
                        "--runs-dir", str(tmp_path), "--no-progress", "--no-cuda"])
    assert summary["global_step"] == steps
    assert summary["agent_updates"] == [a["steps"] // 64 for a in summary["agents"]]
    if env_id == "Pusher-v5":  # 100-step episodes
        assert summary["rounds"] == 4


def _toy_args(**kw) -> "ppo.Args":
    args = ppo.Args()
    for k, v in kw.items():
        setattr(args, k, v)
    args.minibatch_size = args.num_steps // args.num_minibatches
    return args


TANH = dict(hidden_size=64, activation="tanh", ortho_init=True, log_std_init=0.0)  # CleanRL's network
RELU = dict(hidden_size=256, activation="relu", ortho_init=False, log_std_init=-2.0)  # rl-zoo3's
LOSS_FLAGS = [(ent, vloss, norm, grad, dual) for ent in (0.0, 0.01) for vloss in (True, False) for norm in (True, False)
              for grad in (0.5, 1e9) for dual in (None, 1.15)]


# Every combination of the loss flags on CleanRL's network; the zoo's ReLU network under two that
# between them turn every loss flag both ways (the loss code does not depend on the activation).
@pytest.mark.parametrize("ent_coef, clip_vloss, norm_adv, max_grad_norm, dual_clip, network",
                         [(*flags, TANH) for flags in LOSS_FLAGS] +
                         [(0.01, True, True, 0.5, None, RELU), (0.0, False, False, 1e9, 1.15, RELU)],
                         ids=[f"tanh-{k}" for k in range(len(LOSS_FLAGS))] + ["relu-0", "relu-1"])
def test_numpy_learner_matches_torch_autograd(ent_coef, clip_vloss, norm_adv, max_grad_norm, dual_clip, network):
    """The loss flags and both networks, so that neither learner can drift from the other."""
    args = _toy_args(num_steps=256, num_minibatches=4, ent_coef=ent_coef, clip_vloss=clip_vloss, norm_adv=norm_adv,
                     max_grad_norm=max_grad_norm, **network)
    torch.manual_seed(0)
    net = ppo.Agent(11, 3, network["hidden_size"], network["activation"], network["ortho_init"],
                    network["log_std_init"])
    with torch.no_grad():
        net.actor_logstd.add_(0.3 * torch.randn(1, 3))
    nl = ppo.NumpyPPOLearner(copy.deepcopy(net), 3e-4, args)
    tl = ppo.TorchPPOLearner(copy.deepcopy(net), 3e-4, args, torch.device("cpu"))
    rng = np.random.default_rng(0)
    n = 256
    f32 = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    obs = f32(n, 11)
    act = f32(n, 3) * np.float32(np.exp(network["log_std_init"]))  # about as far from the mean as the policy acts
    np.testing.assert_allclose(nl.logprob(obs, act), tl.logprob(obs, act), atol=2e-5)
    np.testing.assert_allclose(nl.value(obs), tl.value(obs), atol=2e-6)
    # old log-probs and values off the current ones, so that both clips are active
    old_lp = tl.logprob(obs, act) + 0.2 * f32(n)
    old_v = tl.value(obs) + 0.3 * f32(n)
    adv, ret = f32(n), f32(n)
    for learner in (nl, tl):
        learner.begin_update(obs, act, old_lp, adv, ret, old_v, dual_clip=dual_clip)
    idx = rng.permutation(n)[:64]
    if dual_clip is not None:  # some samples of the minibatch are past the second clip
        ratio = np.exp(tl.logprob(obs, act) - old_lp)[idx]
        assert np.count_nonzero(ratio > dual_clip) >= 8
    sn, st = nl.train_minibatch(idx), tl.train_minibatch(idx)
    assert 0 < sn["clipfrac"] < 1
    for key in sn:
        assert sn[key] == pytest.approx(float(torch.as_tensor(st[key]).detach()), rel=1e-4, abs=1e-6), key
    grads = {k: p.grad.numpy() for k, p in tl.net.named_parameters()}
    for name, key, transpose in ppo.NumpyPPOLearner._LAYOUT:
        ref = grads[key].T if transpose else grads[key].reshape(nl.g[name].shape)
        np.testing.assert_allclose(nl.g[name], ref, rtol=1e-4, atol=1e-7, err_msg=name)
    if network["activation"] == "relu":
        # Two float paths through ReLUs part where a unit's input comes within rounding of 0 (a
        # few times per hundred steps at this width), so the optimiser's path, which does not
        # depend on the activation, is compared on tanh; here the gradients again, 30 steps on.
        for _ in range(30):
            nl.train_minibatch(rng.permutation(n)[:64])
        net.load_state_dict(nl.torch_state_dict())
        tl = ppo.TorchPPOLearner(copy.deepcopy(net), 3e-4, args, torch.device("cpu"))
        tl.begin_update(obs, act, old_lp, adv, ret, old_v, dual_clip=dual_clip)
        idx = rng.permutation(n)[:64]
        nl.train_minibatch(idx)
        tl.train_minibatch(idx)
        grads = {k: p.grad.numpy() for k, p in tl.net.named_parameters()}
        for name, key, transpose in ppo.NumpyPPOLearner._LAYOUT:
            ref = grads[key].T if transpose else grads[key].reshape(nl.g[name].shape)
            # a sum over the minibatch that nearly cancels: its rounding is relative to the layer's scale
            np.testing.assert_allclose(nl.g[name], ref, rtol=1e-4, atol=1e-4 * np.abs(ref).max() + 1e-7, err_msg=name)
        return
    for _ in range(100):
        idx = rng.permutation(n)[:64]
        nl.train_minibatch(idx)
        tl.train_minibatch(idx)
    sd = nl.torch_state_dict()
    for key, value in tl.net.state_dict().items():
        np.testing.assert_allclose(sd[key].numpy(), value.numpy(), atol=1e-5, err_msg=key)


@pytest.mark.parametrize("dual_clip", [None, 3.0])
def test_far_off_policy_samples_give_finite_updates_and_the_same_in_both_learners(dual_clip):
    """Another policy's rollout (--share-rollouts) can hold actions e^100 times likelier under this
    policy than under the one that took them: the ratio is capped before exp, with no gradient
    through the cap, in both learners, and the update stays finite."""
    args = _toy_args(num_steps=256, num_minibatches=4)
    torch.manual_seed(0)
    net = ppo.Agent(11, 3)
    nl = ppo.NumpyPPOLearner(copy.deepcopy(net), 3e-4, args)
    tl = ppo.TorchPPOLearner(copy.deepcopy(net), 3e-4, args, torch.device("cpu"))
    rng = np.random.default_rng(0)
    f32 = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    obs, act = f32(256, 11), f32(256, 3)
    behaviour_lp = tl.logprob(obs, act) + 0.2 * f32(256)
    behaviour_lp[::4] -= 150.0  # a quarter of the samples far less likely under the behaviour policy
    adv, ret, old_v = f32(256), f32(256), tl.value(obs)
    for learner in (nl, tl):
        learner.begin_update(obs, act, behaviour_lp, adv, ret, old_v, dual_clip=dual_clip)
    for _ in range(3):
        idx = rng.permutation(256)[:64]
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            sn = nl.train_minibatch(idx)
        st = tl.train_minibatch(idx)
        assert all(math.isfinite(float(sn[k])) for k in ("pg_loss", "v_loss", "approx_kl"))
        for key in ("pg_loss", "v_loss", "clipfrac"):
            assert sn[key] == pytest.approx(float(torch.as_tensor(st[key]).detach()), rel=1e-4, abs=1e-6), key
    sd = nl.torch_state_dict()
    for key, value in tl.net.state_dict().items():
        assert np.isfinite(sd[key].numpy()).all()
        np.testing.assert_allclose(sd[key].numpy(), value.numpy(), atol=1e-5, err_msg=key)


def test_fast_wrappers_bit_identical_to_gymnasium():
    def reference():
        env = gym.make("HalfCheetah-v4")
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(env, lambda o: np.clip(o, -10, 10), env.observation_space)
        env = gym.wrappers.NormalizeReward(env, gamma=0.99)
        env = gym.wrappers.TransformReward(env, lambda r: np.clip(r, -10, 10))
        return env

    fast, ref = ppo.make_env("HalfCheetah-v4", 0.99, 0), reference()
    o1, _ = fast.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(1)
    for t in range(1100):  # crosses a time-limit reset
        a = rng.uniform(-1.5, 1.5, 6).astype(np.float32) * (40 if t % 50 == 0 else 1)
        r1, r2 = fast.step(a), ref.step(a)
        assert np.array_equal(r1[0], r2[0]) and r1[0].dtype == r2[0].dtype
        assert r1[1] == r2[1] and r1[2:4] == r2[2:4]
        if r1[2] or r1[3]:
            assert r1[4]["episode"]["r"] == r2[4]["episode"]["r"]
            fast.reset()
            ref.reset()
    assert fast.get_wrapper_attr("return_rms").var == ref.get_wrapper_attr("return_rms").var


class _LinearValue:
    """Stand-in learner: V(s) = s[0]."""

    def value(self, x):
        return np.asarray(x, dtype=np.float32)[:, 0].copy()


def test_gae_episode_boundaries_and_truncation_bootstrap():
    args = _toy_args(num_steps=8, num_minibatches=2, gamma=0.9, gae_lambda=0.8, env_id="HalfCheetah-v4", learning_rate=1e-3)
    agent = ppo.PPOBaseAgent(0, args, torch.device("cpu"))
    agent.learner = _LinearValue()
    rng = np.random.default_rng(0)
    n = 8
    agent.obs[:] = rng.standard_normal(agent.obs.shape).astype(np.float32)
    agent.rewards[:] = rng.standard_normal(n).astype(np.float32)
    agent.terminated[:] = False
    agent.truncated[:] = False
    agent.terminated[2] = True  # episode ends by termination after step 2
    agent.truncated[5] = True  # and by time limit after step 5
    agent.final_obs[5] = rng.standard_normal(agent.obs_dim).astype(np.float32)
    next_obs = rng.standard_normal(agent.obs_dim).astype(np.float32)  # the episode goes on
    values, adv, ret = agent.compute_gae(next_obs)

    v = agent.obs[:, 0].astype(np.float64)
    expected = np.zeros(n)
    last = 0.0
    for t in reversed(range(n)):
        if agent.terminated[t]:
            nv, cont = 0.0, 0.0
        elif agent.truncated[t]:
            nv, cont = float(agent.final_obs[t, 0]), 0.0  # bootstrap, but no GAE across
        elif t == n - 1:
            nv, cont = float(next_obs[0]), 1.0
        else:
            nv, cont = v[t + 1], 1.0
        delta = agent.rewards[t] + args.gamma * nv - v[t]
        last = delta + args.gamma * args.gae_lambda * cont * last
        expected[t] = last
    np.testing.assert_allclose(values, v, rtol=1e-6)
    np.testing.assert_allclose(adv, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ret, expected + v, rtol=1e-5, atol=1e-6)
    agent.env.close()


def test_agent_seeds_differ_by_index_and_repeat():
    args = _toy_args(num_steps=64, num_minibatches=2, learning_rate=1e-3)
    a0 = ppo.PPOBaseAgent(0, args, torch.device("cpu"))
    a0b = ppo.PPOBaseAgent(0, args, torch.device("cpu"))
    a1 = ppo.PPOBaseAgent(1, args, torch.device("cpu"))
    w0, w0b, w1 = (a.learner.actor_arrays()[0][0] for a in (a0, a0b, a1))
    assert np.array_equal(w0, w0b) and not np.array_equal(w0, w1)
    assert a0.env_seed == a0b.env_seed != a1.env_seed
    assert math.isfinite(a0.noise_rng.standard_normal())
    for a in (a0, a0b, a1):
        a.env.close()


# ----------------------------------------------------------------------------------
# --agents: any per-agent hyperparameter


def test_a_preset_is_the_published_config_and_overrides_follow_it():
    import ppo_presets

    args, agents = ppo.parse_args(["--no-shared-policy", "--agents", "zoo:HalfCheetah-v4", "cleanrl",
                                   "zoo:Hopper,learning_rate=3e-4"])
    (cheetah_label, _, cheetah), (cleanrl_label, _, cleanrl), (hopper_label, _, hopper) = agents
    assert (cheetah_label, cleanrl_label, hopper_label) == ("zoo:HalfCheetah", "cleanrl", "zoo:Hopper,lr=0.0003")
    # rl-zoo3's HalfCheetah-v4 entry in this script's terms (SB3's batch_size 64 of n_steps 512; its
    # value loss is twice this script's, so its vf_coef is doubled)
    assert (cheetah.num_steps, cheetah.num_minibatches, cheetah.update_epochs) == (512, 8, 20)
    assert (cheetah.learning_rate, cheetah.gamma, cheetah.gae_lambda, cheetah.clip_coef) == (2.0633e-05, 0.98, 0.92, 0.1)
    assert (cheetah.ent_coef, cheetah.max_grad_norm, cheetah.vf_coef) == (0.000401762, 0.8, 2 * 0.58096)
    assert (cheetah.hidden_size, cheetah.activation, cheetah.ortho_init, cheetah.log_std_init) == (256, "relu", False, -2.0)
    assert (cheetah.clip_vloss, cheetah.anneal_lr, cheetah.norm_adv) == (False, False, True)
    assert (hopper.learning_rate, hopper.num_steps, hopper.num_minibatches) == (3e-4, 512, 16)
    # CleanRL's preset is this script's defaults as they stand (with its annealed step size)
    plain = ppo.Args()
    assert all(getattr(cleanrl, key) == getattr(plain, key) for key in ppo_command_line.AGENT_KEYS if key != "anneal_lr")
    assert cleanrl.anneal_lr
    # every preset sets every per-agent key, and none is a held-out env's
    assert all(set(values) == set(ppo_command_line.AGENT_KEYS) for values in ppo_presets.PRESETS.values())
    assert not any(name.lower().startswith(("zoo:walker", "zoo:ant")) for name in ppo_presets.PRESETS)


def test_a_zoo_preset_runs_with_its_network_and_its_saved_policy_plays(tmp_path):
    """zoo:Hopper beside CleanRL's default, end to end: a 256-wide ReLU actor with log-std -2
    (numpy learner), and the saved agent played back by evaluation with the same network."""
    summary = ppo.main(["--env-id", "Hopper-v4", "--no-shared-policy", "--agents", "zoo:Hopper,num_steps=256",
                        "cleanrl,num_steps=256,num_minibatches=4", "--total-timesteps", "1500", "--selector",
                        "round_robin", "--save-model", "--eval-episodes", "2", "--runs-dir", str(tmp_path),
                        "--no-progress", "--no-cuda"])
    assert summary["agent_labels"] == ["zoo:Hopper,steps=256", "cleanrl,steps=256,minibatches=4"]
    assert summary["agent_updates"][0] >= 1 and summary["eval"]["episodes"] == 2
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    saved = torch.load(str(run_dir / f"{summary['args']['exp_name']}.cleanrl_model"), weights_only=True)
    model = saved["agents"][0]["model"]
    assert model["actor_mean.0.weight"].shape == (256, 11)
    assert torch.all(model["actor_logstd"] < -1.9)  # from -2, after a few updates
    from evaluation import load_agent

    policy = load_agent(str(run_dir / f"{summary['args']['exp_name']}.cleanrl_model"), agent=0)
    assert isinstance(policy.net.actor_mean[1], torch.nn.ReLU)
    assert len(policy.play(1, seed=3)) == 1


def test_mixed_agent_set_runs_each_agent_with_its_own_values(tmp_path):
    """ent_coef x lr, a different rollout length and a narrower network, end to end."""
    agents = ["learning_rate=1e-3,ent_coef=0.01", "learning_rate=1e-4", "num_steps=128,hidden_size=32",
              "learning_rate=1e-4,ent_coef=0.01,anneal_lr=True"]
    proc = run_script(["--env-id", "Pusher-v5", "--no-shared-policy", "--agents", *agents, "--learning-rate", "5e-4",
                       "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2",
                       "--total-timesteps", "4000", "--selector", "round_robin", "--seed", "2"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    _, scalars, _, summary = load_run(tmp_path)
    assert summary["agent_labels"] == ["lr=0.001,ent=0.01", "lr=0.0001", "steps=128,width=32",
                                       "lr=0.0001,ent=0.01,anneal_lr=True"]
    assert summary["learning_rates"] == [1e-3, 1e-4, 5e-4, 1e-4]
    assert summary["agent_overrides"][2] == {"num_steps": 128, "hidden_size": 32}
    own_steps = [256, 256, 128, 256]
    for i, agent in enumerate(summary["agents"]):
        assert summary["agent_updates"][i] == agent["steps"] // own_steps[i] > 0
        lrs = values(scalars, f"agents/{i}/charts/learning_rate")
        assert len(lrs) == summary["agent_updates"][i]
        if i < 3:
            assert lrs == pytest.approx([summary["learning_rates"][i]] * len(lrs), rel=1e-6)
        else:  # annealed over its own solo schedule: 1e-4 * (1 - k / (4000 // 256))
            assert lrs == pytest.approx([1e-4 * (1 - k / (4000 // 256)) for k in range(len(lrs))], rel=1e-5)
    acc = ea.EventAccumulator(glob.glob(os.path.join(str(tmp_path), "*", ""))[0])
    acc.Reload()
    text = acc.Tensors("agents/text_summary")[0].tensor_proto.string_val[0].decode()
    assert "|2|steps=128,width=32|" in text


def test_learning_rates_shortcut_is_the_same_run_as_agents(tmp_path):
    common = ["--env-id", "Pusher-v5", "--num-steps", "128", "--num-minibatches", "4", "--update-epochs", "1",
              "--total-timesteps", "1500", "--seed", "4", "--selector", "ucb"]
    runs = []
    for k, agents in enumerate((["--learning-rates", "1e-3", "1e-4"],
                                ["--agents", "learning_rate=1e-3", "learning_rate=1e-4"])):
        (tmp_path / str(k)).mkdir()
        proc = run_script([*common, *agents], tmp_path / str(k))
        assert proc.returncode == 0, proc.stderr
        _, scalars, _, summary = load_run(tmp_path / str(k))
        runs.append((scalars["selector/agent"], scalars["charts/episodic_return"],
                     scalars["agents/1/losses/value_loss"], summary["agent_labels"]))
    assert runs[0] == runs[1]


def test_the_default_candidates_are_the_runs_a_user_would_make_instead():
    args, agents = ppo.parse_args([])
    assert [label for label, _, _ in agents] == ["lr=0.0003,anneal_lr=True,log_std=-0.5",
                                                 "lr=0.001,desired_kl=0.01,log_std=-0.5", "lr=0.0001,log_std=-0.5"]
    assert [(a.learning_rate, a.anneal_lr, a.desired_kl, a.log_std_init) for _, _, a in agents] == [
        (3e-4, True, None, -0.5), (1e-3, False, 0.01, -0.5), (1e-4, False, None, -0.5)]
    assert args.shared_policy  # one policy, whose action noise starts narrower than CleanRL's
    assert args.selector == "trend_halving" and not args.selector_early_stop
    # the paper's task is one flag away, and its rates are not annealed
    _, paper = ppo.parse_args(["--learning-rates", "1e-2", "1e-3", "1e-4", "1e-5", "1e-6", "--selector", "d3rb"])
    assert [a.learning_rate for _, _, a in paper] == [1e-2, 1e-3, 1e-4, 1e-5, 1e-6]
    assert not any(a.anneal_lr or a.desired_kl or a.log_std_init for _, _, a in paper)


def test_the_zoo_benchmark_chooses_the_default_commands_variant_on_the_other_envs_only():
    import zoo_benchmark as bench

    variant, partial = bench.SELECTION_ROWS["default_logstd_m1"], bench.SELECTION_ROWS["default_gamma098"]

    def env(default, mine, cleanrl=100.0, other=None):
        m = {"CleanRL default alone": {"mean": cleanrl}, bench.ONE_POLICY: {"mean": default},
             variant: {"mean": mine}}
        return m if other is None else {**m, partial: {"mean": other}}

    # the variant gains four times on A and loses a fifth on B and C; a cost (negative) on C
    means = {"A": env(100.0, 400.0, other=1e6), "B": env(100.0, 80.0), "C": env(-10.0, -12.5, cleanrl=-10.0)}
    choice = bench.loeo_default_choice(means)
    assert choice["candidates"] == [bench.ONE_POLICY, variant]  # the row without B and C takes no part
    # on A, judged on B and C, the default; on B (C), judged on A and C (B), the variant
    assert choice["chosen"] == {"A": bench.ONE_POLICY, "B": variant, "C": variant}
    assert choice["geometric_mean"] == pytest.approx(0.8 ** (2 / 3)) and choice["at_least_cleanrl"] == 1
    assert bench.loeo_default_choice({e: {k: v for k, v in m.items() if k != variant} for e, m in means.items()}) is None


def test_the_zoo_benchmark_runs_the_own_config_and_leave_one_env_out_selection(tmp_path, capsys):
    import zoo_benchmark as bench

    common = ["--envs", "Reacher-v4", "--seeds", "1", "--total-timesteps", "6000", "--eval-episodes", "1",
              "--runs-dir", str(tmp_path / "runs"), "--traces-dir", str(tmp_path / "traces"), "--out",
              str(tmp_path / "out.json")]
    bench.main([*common, "--runs", "--setups", "own", "loeo", "loeo_shared"])
    own_figures, _ = bench.grid.read_run_trace(bench.trace_file(bench.Args(traces_dir=str(tmp_path / "traces")),
                                                                "Reacher-v4", 1))
    assert own_figures["agent_labels"] == ["zoo:Reacher"] and own_figures["eval"]["episodes"] == 1
    loeo, _ = bench.grid.read_run_trace(str(tmp_path / "traces" / "Reacher-v4" / "loeo_seed1.csv.gz"))
    assert loeo["agent_labels"][0] == "cleanrl" and "zoo:Reacher" not in loeo["agent_labels"]
    assert len(loeo["agent_labels"]) == 1 + len(bench.zoo_envs()) - 1
    shared, _ = bench.grid.read_run_trace(str(tmp_path / "traces" / "Reacher-v4" / "loeo_shared_seed1.csv.gz"))
    assert shared["agent_labels"] == loeo["agent_labels"] and loeo["shared_updates"] is None
    assert sum(shared["shared_updates"]) > 0  # the candidates also learned from each other's rollouts
    (cell,) = json.loads((tmp_path / "out.json").read_text())["cells"]
    assert "zoo alone" in cell and "leave-one-env-out selection" in cell and "leave-one-env-out, sharing rollouts" in cell
    result = json.loads((tmp_path / "out.json").read_text())
    for row, entry in result["against CleanRL"].items():  # one env: the geometric mean is its own ratio
        mean = result["means"]["Reacher-v4"]
        assert entry["envs"] == ["Reacher-v4"]
        assert entry["geometric_mean"] == pytest.approx(mean["CleanRL default alone"]["mean"] / mean[row]["mean"])
    (cell,) = result["cells"]
    paired = result["paired"]["CleanRL default alone"]["leave-one-env-out selection"]
    assert paired["cells"] == 1 and paired["ahead"] == int(cell["leave-one-env-out selection"] > cell["CleanRL default alone"])
    assert paired["interval"] == [pytest.approx(paired["geometric_mean"])] * 2  # one cell: nothing to resample
    assert bench.loeo_candidates("Pusher-v5") == ["cleanrl", *map(bench.preset, bench.zoo_envs())]
    # the damped set-up is the sharing one with one epoch on another candidate's rollout
    damped = bench.setup_flags("loeo_shared_1epoch", "Reacher-v4", 1)
    assert damped == [*bench.setup_flags("loeo_shared", "Reacher-v4", 1), "--share-epochs", "1"]
    better = bench.setup_flags("loeo_shared_better", "Reacher-v4", 1)
    assert better == [*bench.setup_flags("loeo_shared", "Reacher-v4", 1), "--share-from", "better"]
    # each variant is the three default rules on one policy with the one setting it names changed
    # from CleanRL's, on every rule; the log-std from -0.5 is the default command itself
    rules = ppo.parse_args(["--agents", *ppo_command_line.DEFAULT_RULES])[1]
    assert ppo.parse_args(bench.setup_flags("default_logstd_m05", "Reacher-v4", 1))[1] == ppo.parse_args([])[1]
    for setup, (name, value) in {"default_gamma999": ("gamma", 0.999), "default_gamma098": ("gamma", 0.98),
                                 "default_logstd_m05": ("log_std_init", -0.5), "default_logstd_m1": ("log_std_init", -1.0),
                                 "default_logstd_m2": ("log_std_init", -2.0)}.items():
        changed = ppo.parse_args(bench.setup_flags(setup, "Reacher-v4", 1))[1]
        for (_, _, mine), (_, _, base) in zip(changed, rules, strict=True):
            assert getattr(mine, name) == value != getattr(base, name)
            assert {k for k, v in vars(mine).items() if v != vars(base)[k]} == {name, "agents"}  # and the entries
    for bad, message in ((["--envs", "Walker2d-v4"], "held out"),
                         (["--envs", "Pusher-v5", "--runs", "--setups", "own", "loeo"], "has no zoo preset"),
                         (["--envs", "CartPole-v1"], "not a benchmark env"),
                         (["--setups", "grid"], "unknown set-up 'grid'")):
        with pytest.raises(SystemExit) as refused:
            bench.main([*common, *bad])
        assert message in str(refused.value)
