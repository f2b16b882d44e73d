"""dqn_atari_modsel.py on the real ALE with tiny budgets.

- The frame-ring replay memory against gymnasium's own FrameStackObservation on a real
  Breakout sequence with life losses, game overs, truncations and wrap-around.
- A base agent's round is one whole game.
- A three-architecture run in a subprocess, read back from its event file and summary.json.
- Bad inputs exit non-zero with one line.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import dqn_atari_modsel as dqn
import dqn_bf16
import env_setup
import q_networks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "dqn_atari_modsel.py")
ENV_ID = "BreakoutNoFrameskip-v4"


def test_architectures_match_the_paper():
    import torch

    shapes = {
        "shallow": [(16, 4, 8, 8), (256, 6400), (4, 256)],
        "nature": [(32, 4, 8, 8), (64, 32, 4, 4), (64, 64, 3, 3), (512, 3136), (4, 512)],
        "tiny": [(8, 4, 8, 8), (8, 8, 4, 4), (8, 8, 3, 3), (32, 392), (4, 32)],
    }
    for arch, expected in shapes.items():
        net = dqn.QNetwork(arch, 4)
        weights = [tuple(p.shape) for name, p in net.named_parameters() if name.endswith("weight")]
        assert weights == expected, arch
        out = net(torch.zeros((2, 4, 84, 84), dtype=torch.uint8))
        assert out.shape == (2, 4)
    with pytest.raises(ValueError, match="shallow, nature, tiny"):
        q_networks.build_q_layers("resnet", 4)


def _play_and_check(capacity, chunk_size, steps, seed):
    """Random play; every `check_every` steps compare sampled stacks with the wrapper's."""
    env = dqn.make_env(ENV_ID, seed, max_num_frames_per_episode=700)  # truncations too
    stats = dqn.find_wrapper(env, dqn.GameStats)
    rng = np.random.default_rng(seed)
    rb = dqn.FrameReplayBuffer(capacity, rng=np.random.default_rng(seed + 1), chunk_size=chunk_size)
    records = {}
    obs, _ = env.reset(seed=seed)
    rb.start_episode(obs[-1])
    counts = {"life": 0, "game_over": 0, "truncated": 0}
    checked = 0
    for t in range(steps):
        action = int(rng.integers(env.action_space.n))
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rb.add(next_obs[-1], action, float(np.sign(reward)), terminated, truncated)
        records[t] = (obs.copy(), next_obs.copy(), bool(terminated), bool(truncated), action, float(np.sign(reward)))
        records.pop(t - capacity - 8, None)
        if terminated or truncated:
            if truncated:
                counts["truncated"] += 1
            elif stats.over:
                counts["game_over"] += 1
            else:
                counts["life"] += 1
            obs, _ = env.reset()  # soft reset after a life, real reset after a game
            rb.start_episode(obs[-1])
        else:
            obs = next_obs
        if t % 53 == 0 or t == steps - 1:
            idx = rb.sample_indices(48)
            # and every transition still fully stored, near the tail included
            every = np.arange(rb.tail, rb.head)
            every = every[rb.valid(every)]
            assert len(every) >= len(rb) - 4
            for batch in (idx, every):
                o, n = rb.stacks(batch)
                p = batch % capacity
                for j, k in enumerate(batch):
                    ro, rn, rterm, rtrunc, ract, rrew = records[int(k)]
                    assert np.array_equal(o[j], ro), (t, k)
                    assert np.array_equal(n[j], rn), (t, k)
                    assert rb.terminated[p[j]] == rterm and rb.truncated[p[j]] == rtrunc
                    assert rb.actions[p[j]] == ract and rb.rewards[p[j]] == rrew
                checked += len(batch)
            frames, actions, rewards, dones = rb.sample(32)
            assert frames.shape == (32, 5, 84, 84) and frames.dtype == np.uint8
    env.close()
    return rb, counts, checked


def test_frame_ring_matches_frame_stack_observation():
    rb, counts, checked = _play_and_check(capacity=500, chunk_size=128, steps=2600, seed=3)
    assert rb.head == 2600 and len(rb) == 500 and rb.tail == 2100  # wrapped around five times
    assert len(rb._chunks) == 4  # grew in chunks of 128
    assert counts["life"] > 10 and counts["game_over"] > 0 and counts["truncated"] > 0, counts
    assert len(rb._resets) > 16  # the reset-frame store grew as well
    assert checked > 10000


def test_frame_ring_single_chunk_and_not_full():
    rb, counts, _ = _play_and_check(capacity=1000, chunk_size=1 << 16, steps=600, seed=4)
    assert len(rb) == 600 and rb.tail == 0 and len(rb._chunks) == 1
    assert rb.bytes_per_transition() == 84 * 84 + dqn.FrameReplayBuffer.META_BYTES


def test_a_round_is_one_whole_game():
    args = dqn.Args(total_timesteps=100_000, learning_starts=10**9, buffer_size=5000, architecture="tiny")
    agent = dqn.DQNBaseAgent(0, args, dqn.torch.device("cpu"), 4)
    calls = []
    inner_step = agent.env.step

    def counting_step(action):
        out = inner_step(action)
        calls.append(out)
        return out

    agent.env.step = counting_step
    writer = _NullWriter()
    total = 0
    for _ in range(3):
        calls.clear()
        finished, score, length, taken = agent.play_round(0, 10_000, writer, lambda step: None)
        assert finished and length == taken == len(calls)
        ale = agent.env.unwrapped.ale
        assert ale.game_over() and ale.lives() == 0  # the real game over, not a lost life
        lives_lost = sum(1 for c in calls if c[2])  # terminal for learning at each life
        assert lives_lost == 5
        assert score == sum(c[1] for c in calls)  # unclipped
        total += length
    assert agent.steps == total and agent.games == 3


class _NullWriter:
    def add_scalar(self, *a, **k):
        pass


def _run(*argv, timeout=300):
    return subprocess.run([sys.executable, SCRIPT, *argv], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_three_architecture_run(tmp_path):
    budget, starts = 1800, 150
    proc = _run("--env-id", ENV_ID, "--total-timesteps", str(budget), "--learning-starts", str(starts),
                "--buffer-size", "1500", "--runs-dir", str(tmp_path), "--no-progress", "--seed", "2",
                "--target-network-frequency", "200", "--torch-threads", "1", "--batch-size", "8")
    assert proc.returncode == 0, proc.stderr
    (run_name,) = os.listdir(tmp_path)
    assert run_name.startswith(f"{ENV_ID}__dqn_atari_modsel__trend_halving__2__")
    run_dir = tmp_path / run_name
    summary = json.loads((run_dir / "summary.json").read_text())
    s = _scalars(str(run_dir))

    rounds = s["selector/agent"]
    lengths = [v for _, v in s["charts/episodic_length"]]
    returns = [v for _, v in s["charts/episodic_return"]]
    n = len(rounds)
    assert n == summary["rounds"] > 3
    assert len(lengths) == len(returns) == n
    for tag in ("charts/SPS", "selector/normalized_return"):
        assert tag in s, tag
    for i in range(3):
        assert len(s[f"selector/fraction/{i}"]) == n
    steps = [a["steps"] for a in summary["agents"]]
    assert sum(steps) == summary["global_step"] == budget
    chosen = [int(v) for _, v in rounds]
    for i, agent in enumerate(summary["agents"]):
        mine = [k for k, c in enumerate(chosen) if c == i]
        assert agent["rounds"] == len(mine)
        assert agent["label"] == ["shallow", "nature", "tiny"][i]
        assert agent["fraction"] == pytest.approx(len(mine) / n)
        if mine:
            assert [v for _, v in s[f"agents/{i}/episodic_return"]] == [returns[k] for k in mine]
            last10 = [returns[k] for k in mine][-10:]
            assert agent["mean_return_last10"] == pytest.approx(np.mean(last10), rel=1e-5)
        # every logged round is one full game: its steps are exactly the agent's steps
        # between real resets; only the game cut by the budget is missing
        played = sum(lengths[k] for k in mine)
        games = summary["agent_games"][i]
        if games == len(mine):
            assert played == agent["steps"]
        else:
            assert games == len(mine) + 1 and played < agent["steps"]
        if agent["steps"] > starts + 100:
            for tag in ("losses/td_loss", "q_values"):
                assert f"agents/{i}/{tag}" in s, (i, tag)
        if agent["steps"] > 0:
            assert f"agents/{i}/epsilon" in s
    assert sum(1 for i in range(3) if summary["agent_games"][i] > summary["agents"][i]["rounds"]) <= 1
    # a Breakout game is five lives: well over one life's steps, returns unclipped sums
    assert min(lengths) >= 5 * 20
    # fractions sum to 1 at every round and agree with the summary at the end
    for k in range(n):
        assert sum(s[f"selector/fraction/{i}"][k][1] for i in range(3)) == pytest.approx(1.0, abs=1e-5)
    assert sum(a["fraction"] for a in summary["agents"]) == pytest.approx(1.0)
    for i in range(3):
        assert s[f"selector/fraction/{i}"][-1][1] == pytest.approx(summary["agents"][i]["fraction"], abs=1e-6)
    # global steps of the rounds: increasing, and the last one no later than the budget
    at = [step for step, _ in rounds]
    assert at == sorted(at) and at[-1] <= budget
    assert summary["selector_mean_return_last10"] == pytest.approx(np.mean(returns[-10:]), rel=1e-5)
    assert summary["architectures"] == ["shallow", "nature", "tiny"]
    assert summary["bytes_per_transition"] == 84 * 84 + dqn.FrameReplayBuffer.META_BYTES
    # per-agent time inside its games: positive for every agent that played, and together
    # no more than the training loop's wall time
    seconds = [a["seconds"] for a in summary["agents"]]
    assert all(sec > 0 for sec in seconds) and sum(seconds) <= summary["wall_time_s"]
    for a in summary["agents"]:
        assert a["sps"] == pytest.approx(a["steps"] / a["seconds"])


def _check_one_error_line(stderr: str, needle: str) -> None:
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith(("A.L.E", "[Powered"))]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ") and needle in lines[0], lines[0]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--architectures", "nature", "resnet"], "unknown architecture 'resnet'; valid: shallow, nature, tiny"),
        (["--env-id", "NoSuchGameNoFrameskip-v4"], "cannot make environment"),
        (["--env-id", "HalfCheetah-v4"], "is a MuJoCo env; this script trains DQN on Atari games such as "
                                         "BreakoutNoFrameskip-v4 and MinAtar games such as MinAtar/Breakout-v1: "
                                         "run ppo_mujoco_modsel.py --env-id HalfCheetah-v4"),
        (["--buffer-size", "100000000", "--total-timesteps", "100000000"], "largest --buffer-size that fits is"),
        # independent agents: one memory each, so each agent's own buffer_size counts
        (["--agents", "architecture=nature", "architecture=nature,buffer_size=100000000", "--total-timesteps",
          "100000000", "--no-share-replay"], "min(1,000,000 + 100,000,000, 100,000,000)"),
        (["--agents", "architecture=resnet"], "agent 0 (resnet): unknown architecture 'resnet'"),
        (["--agents", "gamma=0.9,width=3"], "'width' is unknown; valid keys: architecture, learning_rate"),
        (["--agents", "env_id=PongNoFrameskip-v4"], "'env_id' is a run-level setting"),
        (["--agents", "target_network_frequency=often"], "target_network_frequency takes an integer"),
        (["--agents", "tau=0"], "agent 0 (tau=0): tau must be in (0, 1]"),
        (["--gamma", "1.5"], "gamma must lie in [0, 1], got 1.5"),
        (["--agents", "start_e=2"], "start_e must lie in [0, 1], got 2.0"),
        (["--end-e", "-0.1"], "end_e must lie in [0, 1], got -0.1"),
        (["--agents", "architecture=tiny", "--architectures", "tiny"], "either --agents or --architectures"),
    ],
)
def test_bad_inputs_one_line(argv, needle, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        dqn.main([*argv, "--runs-dir", str(tmp_path), "--no-progress"])
    assert exc.value.code not in (0, None)
    _check_one_error_line(capsys.readouterr().err, needle)
    assert not os.listdir(tmp_path)  # failed before any run folder or agent


def test_bad_input_in_a_subprocess_prints_no_traceback(tmp_path):
    proc = _run("--architectures", "nature", "resnet", "--runs-dir", str(tmp_path), "--no-progress", timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    _check_one_error_line(proc.stderr, "unknown architecture 'resnet'; valid: shallow, nature, tiny")
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize("game", ["Breakout", "MsPacman", "Asterix", "Pong"])
def test_the_four_games_make_and_step(game):
    env_id = f"{game}NoFrameskip-v4"
    n_actions, max_steps, frame_shape = env_setup.check_game_env(env_id)
    assert max_steps == 108000 // 4 and frame_shape == (84, 84)
    env = dqn.make_env(env_id, 0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert (obs[0] == obs[3]).all()  # a fresh stack repeats the first frame
    fire = "FIRE" in env.unwrapped.get_action_meanings()
    assert fire == (game in ("Breakout", "Pong"))
    for _ in range(60):
        obs, reward, terminated, truncated, _ = env.step(int(env.action_space.sample()))
        if terminated or truncated:
            obs, _ = env.reset()
    assert env.action_space.n == n_actions
    env.close()


def test_mixed_agent_set_two_architectures_by_two_target_periods(tmp_path):
    agents = ["architecture=tiny,target_network_frequency=20", "architecture=tiny,target_network_frequency=60",
              "architecture=shallow,target_network_frequency=20",
              "architecture=shallow,target_network_frequency=60,buffer_size=150,learning_rate=2.5e-4"]
    proc = _run("--agents", *agents, "--total-timesteps", "1200", "--learning-starts", "50", "--buffer-size", "1000",
                "--train-frequency", "8", "--selector", "round_robin", "--runs-dir", str(tmp_path), "--no-progress",
                "--no-cuda", "--seed", "3", "--torch-threads", "1", "--batch-size", "8", "--no-share-replay", timeout=300)
    assert proc.returncode == 0, proc.stderr
    (run_name,) = os.listdir(tmp_path)
    summary = json.loads((tmp_path / run_name / "summary.json").read_text())
    s = _scalars(str(tmp_path / run_name))
    assert summary["agent_labels"] == ["tiny,target_freq=20", "tiny,target_freq=60", "shallow,target_freq=20",
                                       "shallow,target_freq=60,buffer=150,lr=0.00025"]
    assert summary["architectures"] == ["tiny", "tiny", "shallow", "shallow"]
    assert summary["learning_rates"] == [1e-4, 1e-4, 1e-4, 2.5e-4]
    for i, (agent, period) in enumerate(zip(summary["agents"], [20, 60, 20, 60])):
        steps = agent["steps"]
        # a target update at every own step s in (learning_starts, steps) with s % period == 0
        expected = sum(1 for s_ in range(51, steps) if s_ % period == 0)
        assert summary["agent_target_updates"][i] == expected > 0
        assert [v for _, v in s[f"agents/{i}/target_updates"]] == list(range(1, expected + 1))
    assert summary["replay_transitions"][3] <= 150 < summary["replay_transitions"][2]
    for i in (0, 2):
        assert sum(p.numel() for p in dqn.QNetwork(summary["architectures"][i], 4).parameters()) > 0


# ---------------------------------------------------------------------------------------
# --bf16


def test_bf16_run_trains_in_bfloat16_with_float32_weights(tmp_path):
    import torch

    if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        pytest.skip("this CPU has no bfloat16 instructions")
    import dqn_atari_modsel as dqn

    args, specs = dqn.parse_args(["--architectures", "tiny", "--bf16", "--no-cuda", "--buffer-size", "500"])
    agent = dqn.DQNBaseAgent(0, specs[0][2], torch.device("cpu"), 4)
    q = agent.q_bf16(torch.zeros(2, 4, 84, 84, dtype=torch.uint8).contiguous(memory_format=torch.channels_last))
    assert q.dtype == torch.bfloat16  # the forward pass runs in bfloat16 ...
    assert all(p.dtype == torch.float32 for p in agent.q_network.parameters())  # ... on float32 weights
    agent.env.close()

    proc = subprocess.run([sys.executable, SCRIPT, "--architectures", "tiny", "tiny", "--bf16", "--total-timesteps",
                           "900", "--learning-starts", "100", "--buffer-size", "900", "--runs-dir", str(tmp_path),
                           "--run-name", "bf16", "--no-progress", "--no-cuda", "--torch-threads", "1",
                           "--batch-size", "8", "--save-model"], capture_output=True, text=True, timeout=600, cwd=str(tmp_path))
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((tmp_path / "bf16" / "summary.json").read_text())
    assert summary["precision"].startswith("bfloat16 autocast") and summary["args"]["bf16"] is True
    assert summary["precision"].endswith(", denormals flushed to zero")  # on CPU, before any thread starts
    flags = dqn_bf16.cpu_flags()
    if flags is not None:  # a CPU without bf16 units is told so, once, and the summary says emulated
        native = bool(flags.intersection(dqn_bf16.NATIVE_BF16_FLAGS))
        assert ("emulated" in summary["precision"]) is (not native)
        assert proc.stderr.count("warning: --bf16") == (0 if native else 1)
    assert summary["global_step"] == 900 and sum(summary["agent_updates"]) > 100 and not summary["retired"]
    saved = torch.load(tmp_path / "bf16" / "recommended_agent.cleanrl_model", weights_only=False)
    assert all(v.dtype == torch.float32 and torch.isfinite(v).all() for v in saved["model"].values())
    assert all(v.dtype == torch.float32 for s in saved["optimizer"]["state"].values() for v in s.values()
               if torch.is_tensor(v) and v.dim() > 0)  # Adam's moments stay float32


def test_bf16_copies_give_exactly_what_autocast_gives(tmp_path):
    """--bf16 acts and steps through bfloat16 copies of the networks, cast once per change of
    the weights: every gradient step, target refresh and greedy action must equal, bit for
    bit, the same step under torch.autocast on the float32 networks."""
    import copy

    import numpy as np
    import torch
    import torch.nn.functional as F

    if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        pytest.skip("this CPU has no bfloat16 instructions")
    import dqn_atari_modsel as dqn

    _, specs = dqn.parse_args(["--architectures", "nature", "--bf16", "--no-cuda", "--buffer-size", "400",
                               "--batch-size", "8", "--learning-rate", "1e-3"])
    agent = dqn.DQNBaseAgent(0, specs[0][2], torch.device("cpu"), 4)
    rng = np.random.default_rng(3)
    agent.rb.start_episode(rng.integers(0, 255, (84, 84), dtype=np.uint8))
    for _ in range(300):
        agent.rb.add(rng.integers(0, 255, (84, 84), dtype=np.uint8), int(rng.integers(4)),
                     float(rng.integers(-1, 2)), bool(rng.random() < 0.05), False)
    ref_q, ref_target = copy.deepcopy(agent.q_network), copy.deepcopy(agent.target_network)
    ref_opt = torch.optim.Adam(ref_q.parameters(), lr=1e-3, fused=True)
    sample_rng = copy.deepcopy(agent.replay_rng)

    class Quiet:
        def add_scalar(self, *args, **kwargs):
            pass

    def autocast_step():
        frames, actions, rewards, dones = agent.rb.sample(8, sample_rng)
        x = torch.from_numpy(frames)
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            target_max = ref_target(x[:, 1:]).max(dim=1).values.float()
        td_target = torch.from_numpy(rewards) + 0.99 * target_max * (1 - torch.from_numpy(dones))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            q_values = ref_q(x[:, :4].contiguous(memory_format=torch.channels_last))
        old_val = q_values.float().gather(1, torch.from_numpy(actions).unsqueeze(1)).squeeze(1)
        ref_opt.zero_grad()
        F.mse_loss(td_target, old_val).backward()
        ref_opt.step()

    for step in range(6):
        if step == 3:  # a target refresh in between: the target's copy must follow it
            agent.update_target()
            ref_target.load_state_dict(ref_q.state_dict())
        agent.gradient_step(0, Quiet(), log=False)
        autocast_step()
    moved = [not torch.equal(a, b) for a, b in zip(agent.q_network.parameters(), agent.target_network.parameters())]
    assert any(moved)  # the steps did change the weights, so the comparison below means something
    for mine, theirs in zip(agent.q_network.parameters(), ref_q.parameters()):
        assert mine.dtype == torch.float32 and torch.equal(mine, theirs)
    frames = torch.from_numpy(agent.rb.sample(4, sample_rng)[0][:, :4].copy())
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        expected = ref_q(frames)
    with torch.inference_mode():
        assert torch.equal(agent.q_bf16(frames), expected)  # what a greedy action is chosen by
    every_value = torch.arange(256, dtype=torch.uint8)
    assert torch.equal(dqn.scale_frames(every_value, torch.bfloat16), (every_value / 255.0).to(torch.bfloat16))
    # a resumed agent starts from copies of the restored weights, not of its fresh ones
    resumed = dqn.DQNBaseAgent(0, specs[0][2], torch.device("cpu"), 4)
    resumed.restore(agent.checkpoint_state())
    for mine, theirs in [(resumed.q_bf16, agent.q_bf16), (resumed.target_bf16, agent.target_bf16)]:
        assert all(torch.equal(a, b) for a, b in zip(mine.parameters(), theirs.parameters()))
    agent.env.close(), resumed.env.close()


@pytest.mark.parametrize("flags, emulated", [({"avx512f", "avx512bw"}, True), ({"avx512f", "amx_bf16"}, False),
                                             ({"avx512f", "avx512_bf16"}, False)])
def test_bf16_without_bf16_units_warns_that_it_is_emulated(monkeypatch, capsys, flags, emulated):
    import torch

    import dqn_atari_modsel as dqn

    if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        pytest.skip("this CPU has no bfloat16 instructions")
    monkeypatch.setattr(dqn_bf16, "cpu_flags", lambda: flags)
    args, _ = dqn.parse_args(["--bf16", "--no-cuda"])
    precision = dqn_bf16.check_bf16(args)
    err = capsys.readouterr().err
    assert ("emulated" in precision) is emulated
    assert err.count("warning: --bf16") == int(emulated) and len(err.strip().splitlines()) == int(emulated)
    args, _ = dqn.parse_args(["--no-cuda"])
    assert dqn_bf16.check_bf16(args) == "float32"


def test_resuming_a_float32_run_with_bf16_is_refused(tmp_path, capsys):
    import signal

    import checkpoints
    import dqn_atari_modsel as dqn

    # killed at a chosen step, with a checkpoint at every round boundary before it
    proc = subprocess.run([sys.executable, SCRIPT, "--architectures", "tiny", "--total-timesteps", "50000",
                           "--learning-starts", "100", "--buffer-size", "2000", "--runs-dir", str(tmp_path),
                           "--run-name", "fp32", "--no-progress", "--no-cuda", "--torch-threads", "1",
                           "--checkpoint-every", "1e-9"], capture_output=True, text=True, cwd=str(tmp_path),
                          env={**os.environ, checkpoints.SIGNAL_AT_STEP_VARIABLE: "SIGKILL@1500"})
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    path = tmp_path / "fp32" / checkpoints.CHECKPOINT_NAME
    assert checkpoints.read_meta(str(path))["args"]["bf16"] is False  # the checkpoint records the precision
    from command_line import ConfigurationError

    with pytest.raises(ConfigurationError, match="--bf16 would change it"):  # the command line prints it in one line
        dqn.parse_args(["--resume", str(tmp_path / "fp32"), "--bf16"])


def test_the_family_defaults_the_help_names_are_the_ones_the_script_uses():
    import ast
    import re

    import dqn_atari_modsel as script
    from dqn_command_line import FAMILY_DEFAULTS

    tree = ast.parse(open(script.__file__).read())
    (args_class,) = [node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == "Args"]
    helps = {field.target.id: doc.value.value for field, doc in zip(args_class.body, args_class.body[1:])
             if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr)}
    for key in ("buffer_size", "learning_starts"):
        atari, minatar = re.search(r"\(None: (\d+); on MinAtar (\d+)\)", helps[key]).groups()
        assert (int(atari), int(minatar)) == (FAMILY_DEFAULTS["atari"][key], FAMILY_DEFAULTS["minatar"][key])
    atari, minatar = re.search(r"\(None: ([\w ]+), on MinAtar ([\w ]+)\)", helps["architectures"]).groups()
    assert atari.split() == FAMILY_DEFAULTS["atari"]["architectures"]
    assert minatar.split() == FAMILY_DEFAULTS["minatar"]["architectures"]
