"""--desired-kl: rsl_rl's KL-adaptive step size, in the rule's arithmetic, in both learners and in
real runs (its path in TensorBoard, the refusal beside --anneal-lr, exact resume after SIGKILL)."""

from __future__ import annotations

import copy
import os
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import ppo_fast  # noqa: E402
import ppo_mujoco_modsel as ppo  # noqa: E402
from test_checkpoints import kill_resume_and_compare, start, wait_until_frozen  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_rule_on_a_scripted_kl_sequence():
    desired, lr, path = 0.01, 1e-3, []
    # above 2x: / 1.5; inside [x/2, 2x]: kept; exactly 2x or x/2: kept; 0 (no move at all) or a float32
    # residue of 0: kept; below x/2: x 1.5
    for kl in (0.03, 0.025, 0.01, 0.02, 0.005, 0.0, 3e-14, 0.004, 0.001):
        lr = ppo.kl_adaptive_lr(lr, kl, desired)
        path.append(lr)
    expected = [1e-3 / 1.5, 1e-3 / 1.5**2, 1e-3 / 1.5**2, 1e-3 / 1.5**2, 1e-3 / 1.5**2, 1e-3 / 1.5**2,
                1e-3 / 1.5**2, 1e-3 / 1.5, 1e-3]
    assert path == pytest.approx(expected, rel=1e-12)


def test_the_rate_stays_within_its_clamps():
    lr = 1e-3
    for _ in range(40):
        lr = ppo.kl_adaptive_lr(lr, 1.0, 0.01)
    assert lr == ppo_fast.KL_ADAPTIVE_MIN_LR == 1e-5
    for _ in range(40):
        lr = ppo.kl_adaptive_lr(lr, 1e-6, 0.01)
    assert lr == ppo_fast.KL_ADAPTIVE_MAX_LR == 1e-2


def test_gaussian_kl_is_the_closed_form():
    rng = np.random.default_rng(3)
    old_mu, mu = rng.standard_normal((50, 4)), rng.standard_normal((50, 4))
    old_logstd, logstd = 0.3 * rng.standard_normal(4), 0.3 * rng.standard_normal(4)
    old = torch.distributions.Normal(torch.tensor(old_mu), torch.tensor(np.exp(old_logstd)))
    new = torch.distributions.Normal(torch.tensor(mu), torch.tensor(np.exp(logstd)))
    reference = torch.distributions.kl_divergence(old, new).sum(1).mean().item()
    assert ppo.gaussian_kl(old_mu, old_logstd, mu, logstd) == pytest.approx(reference, rel=1e-10)
    assert ppo.gaussian_kl(mu, logstd, mu, logstd) == pytest.approx(0.0, abs=1e-12)


def test_numpy_and_torch_learners_adapt_the_same_way():
    args = ppo.Args(num_steps=256, num_minibatches=4)
    args.minibatch_size = 64
    torch.manual_seed(0)
    net = ppo.Agent(11, 3)
    learners = [ppo.NumpyPPOLearner(copy.deepcopy(net), 1e-3, args),
                ppo.TorchPPOLearner(copy.deepcopy(net), 1e-3, args, torch.device("cpu"))]
    rng = np.random.default_rng(0)
    obs, act = rng.standard_normal((256, 11)).astype(np.float32), rng.standard_normal((256, 3)).astype(np.float32)
    adv, ret = rng.standard_normal(256).astype(np.float32), rng.standard_normal(256).astype(np.float32)
    old_lp, old_v = learners[1].logprob(obs, act), learners[1].value(obs)
    paths = [[], []]
    for learner, path in zip(learners, paths):
        learner.begin_update(obs, act, old_lp, adv, ret, old_v, desired_kl=0.001)
    for _ in range(30):
        idx = rng.permutation(256)[:64]
        for learner, path in zip(learners, paths):
            learner.train_minibatch(idx)
            path.append(learner.lr)
    assert paths[0] == pytest.approx(paths[1], rel=1e-9)
    assert len(set(paths[0])) > 3 and max(paths[0]) > 1e-3 and min(paths[0]) < 1e-3  # it went up and down


KL_RUN = [os.path.join(ROOT, "ppo_mujoco_modsel.py"), "--env-id", "Pusher-v5", "--total-timesteps", "12000",
          "--agents", "learning_rate=1e-3,desired_kl=0.01", "learning_rate=3e-4,desired_kl=0.002",
          "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2", "--selector", "round_robin"]


def test_a_kl_adaptive_run_logs_its_rate_and_resumes_exactly_after_sigkill(tmp_path):
    reference = start(KL_RUN, tmp_path, "reference")
    killed = start(KL_RUN, tmp_path, "killed", stop_at=4000)
    wait_until_frozen(killed)
    kill_resume_and_compare(KL_RUN, tmp_path, killed, reference)

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tmp_path / "reference"), size_guidance={"scalars": 0})
    acc.Reload()
    for agent in (0, 1):
        rates = [e.value for e in acc.Scalars(f"agents/{agent}/charts/learning_rate")]
        assert len(rates) >= 15  # one point per update
        assert len(set(rates)) > 1  # the rate moved
        assert all(1e-5 * (1 - 1e-6) <= r <= 1e-2 * (1 + 1e-6) for r in rates)


def test_desired_kl_with_anneal_lr_is_refused_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "ppo_mujoco_modsel.py"), "--desired-kl", "0.01",
                           "--anneal-lr", "--runs-dir", str(tmp_path / "runs")], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "desired_kl and anneal_lr" in proc.stderr
    assert not os.path.exists(tmp_path / "runs")  # refused before any work
