"""dqn_atari_modsel.py on MinAtar's games (the real minatar package), tiny budgets.

- The three MinAtar networks, and the observation as the network sees it.
- The replay memory with one frame per observation against the env's own observations.
- A default run and an AdaQN-rule run read back from summary.json and the event file.
- Networks, flags and ids of the other kind of game refused in one line before anything is built.
(Exact resume after SIGKILL: tests/test_checkpoints.py.)
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import dqn_atari_modsel as dqn
import dqn_shared_replay

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "dqn_atari_modsel.py")
ENV_ID = "MinAtar/Breakout-v1"
TINY = ["--total-timesteps", "3000", "--learning-starts", "300", "--buffer-size", "2000", "--batch-size", "8",
        "--target-network-frequency", "200", "--torch-threads", "1", "--no-progress", "--seed", "3"]


def test_minatar_networks_take_the_game_channels():
    shapes = {
        "minatar": [(16, 6, 3, 3), (128, 1024), (5, 128)],
        "minatar_deep": [(16, 6, 3, 3), (32, 16, 3, 3), (32, 32, 3, 3), (256, 512), (5, 256)],
        "minatar_tiny": [(8, 6, 3, 3), (8, 8, 3, 3), (8, 8, 3, 3), (32, 128), (5, 32)],
    }
    for arch, expected in shapes.items():
        net = dqn.QNetwork(arch, 5, in_channels=6)
        assert [tuple(p.shape) for n, p in net.named_parameters() if n.endswith("weight")] == expected, arch
        assert net(torch.zeros((3, 6, 10, 10), dtype=torch.uint8)).shape == (3, 5)


REGISTRY_CHECK = """
import sys
import gymnasium as gym
import env_setup
assert env_setup.env_family("BreakoutNoFrameskip-v4") == "atari"
assert "minatar" not in sys.modules, "naming an Atari id imported minatar"
ours = {k: (v.entry_point, v.kwargs) for k, v in gym.envs.registry.items() if k.startswith("MinAtar/")}
for k in ours:
    del gym.envs.registry[k]
import minatar.gym
minatar.gym.register_envs()
theirs = {k: (v.entry_point, v.kwargs) for k, v in gym.envs.registry.items() if k.startswith("MinAtar/")}
assert len(ours) == 10 and ours == theirs, (ours, theirs)
"""


def test_the_ids_are_minatars_own_and_an_atari_run_does_not_import_it():
    proc = subprocess.run([sys.executable, "-c", REGISTRY_CHECK], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_minatar_install_that_cannot_be_imported_is_one_line_before_anything_is_written(tmp_path):
    """The ids are registered by name, so a package that is found but fails on import (a missing
    dependency) is first seen when the game is made: one line naming the cause, no run folder."""
    fake = tmp_path / "site" / "minatar"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('No module named seaborn_core')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), ROOT])}
    runs = tmp_path / "runs"
    proc = subprocess.run([sys.executable, SCRIPT, "--env-id", ENV_ID, *TINY, "--runs-dir", str(runs)],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert proc.returncode != 0
    line = _one_error_line(proc.stderr)
    assert line.startswith(f"error: cannot make environment '{ENV_ID}'") and "seaborn_core" in line, line
    assert not runs.exists() or not os.listdir(runs)


def test_the_observation_is_the_grid_channels_first_on_the_frames_scale():
    env = dqn.make_env("MinAtar/Seaquest-v1", seed=4)
    raw = env.unwrapped
    obs, _ = env.reset(seed=4)
    for _ in range(50):
        grid = raw.game.state()  # (10, 10, C) booleans
        assert obs.dtype == np.uint8 and obs.shape == (grid.shape[2], 10, 10) == env.observation_space.shape
        np.testing.assert_array_equal(obs, np.moveaxis(grid, -1, 0).astype(np.uint8) * 255)
        obs, _, terminated, truncated, _ = env.step(int(env.action_space.sample()))
        if terminated or truncated:
            obs, _ = env.reset()
    assert obs.any()  # a game that shows something: the test compared real grids
    # the network's own x / 255 gives MinAtar's 0/1 inputs
    assert dqn.scale_frames(torch.from_numpy(obs), torch.float32).unique().tolist() in ([0.0, 1.0], [0.0])


def test_the_ring_with_one_frame_per_observation_gives_the_env_observations():
    env = dqn.make_env("MinAtar/Asterix-v1", seed=1)
    rng = np.random.default_rng(1)
    capacity = 700  # wraps around
    rb = dqn.FrameReplayBuffer(capacity, env.observation_space.shape, stack=1, rng=np.random.default_rng(2),
                               chunk_size=256)
    obs, _ = env.reset(seed=1)
    rb.start_episode(obs)
    records, episodes = {}, 0
    for t in range(2000):
        action = int(rng.integers(env.action_space.n))
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rb.add(next_obs, action, float(np.sign(reward)), terminated, truncated)
        records[t] = (obs.copy(), next_obs.copy(), action, float(np.sign(reward)), bool(terminated))
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
            rb.start_episode(obs)
        else:
            obs = next_obs
        if t % 97 == 0 and t > 10:
            idx = rb.sample_indices(64)
            frames = rb.gather(idx)
            assert frames.shape == (64, 2, *env.observation_space.shape)
            got_obs, got_next = rb.split(frames)
            for k, u in enumerate(idx):
                o, n, a, r, term = records[int(u)]
                np.testing.assert_array_equal(got_obs[k], o)
                np.testing.assert_array_equal(got_next[k], n)
                p = int(u) % capacity
                assert (rb.actions[p], rb.rewards[p], rb.terminated[p]) == (a, r, term)
    assert episodes > 10 and rb.head == 2000 and len(rb) == capacity
    assert rb.bytes_per_transition(env.observation_space.shape) == 4 * 100 + dqn.FrameReplayBuffer.META_BYTES


def _run(*argv, timeout=300):
    return subprocess.run([sys.executable, SCRIPT, *argv], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


@pytest.fixture(scope="module")
def minatar_runs(tmp_path_factory):
    """The default command and the paper's independent agents on TINY, each run once for the
    tests below: {"shared"|"independent": run folder}."""
    folders = {}
    for name, flags in {"shared": [], "independent": ["--no-share-replay"]}.items():
        parent = tmp_path_factory.mktemp(name)
        proc = _run("--env-id", ENV_ID, *TINY, "--runs-dir", str(parent), *flags)
        assert proc.returncode == 0, proc.stderr[-3000:]
        (run_name,) = os.listdir(parent)  # the id's "/" makes no folder of its own
        assert run_name.startswith("MinAtar-Breakout-v1__dqn_atari_modsel__")
        folders[name] = parent / run_name
    return folders


@pytest.mark.parametrize("independent", [False, True])
def test_a_default_minatar_run(minatar_runs, independent):
    run_dir = minatar_runs["independent" if independent else "shared"]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["architectures"] == ["minatar", "minatar_deep", "minatar_tiny"]
    assert summary["args"]["learning_starts"] == 300 and summary["args"]["architecture"] == "minatar"
    assert summary["bytes_per_transition"] == 4 * 100 + dqn.FrameReplayBuffer.META_BYTES
    assert sum(a["steps"] for a in summary["agents"]) == summary["global_step"] == 3000
    kept = summary["recommended_agent"]
    if independent:
        assert summary["replay_memories"] == 3 and summary["train_agents"] == "acting"
        learned = [i for i, a in enumerate(summary["agents"]) if a["steps"] > 300 + 50]
        assert learned and all(summary["agent_updates"][i] > 0 for i in learned)
        # independent agents learn from their own steps only: the tax, in the summary
        for i, agent in enumerate(summary["agents"]):
            assert summary["agent_learned_steps"][i] <= agent["steps"]
        assert summary["kept_agent_learned_share"] == summary["agent_learned_steps"][kept] / 3000 < 1
    else:
        # one memory that the kept network trained on at every 4th run step past the start, the
        # last at run step 2,996: it learned from the first 2,997 transitions, whoever played
        assert summary["replay_memories"] == 1 and summary["train_agents"] == "all"
        assert summary["agent_updates"][kept] == len(range(304, 3000, 4))
        assert summary["agent_learned_steps"][kept] == 2997
        assert summary["kept_agent_learned_share"] == 2997 / 3000
    s = _scalars(run_dir)
    returns = [v for _, v in s["charts/episodic_return"]]
    assert len(returns) == summary["rounds"] > 20
    # a MinAtar Breakout score is the number of bricks hit: whole numbers, unclipped
    assert all(float(r).is_integer() and r >= 0 for r in returns)


def test_a_network_the_selector_drops_stops_training(minatar_runs):
    """trend_halving keeps one network after its first rung: from then on only that one takes
    gradient steps, the others' stop where they were dropped."""
    summary = json.loads((minatar_runs["shared"] / "summary.json").read_text())
    s = _scalars(minatar_runs["shared"])
    kept = summary["recommended_agent"]
    assert summary["agent_updates"][kept] == len(range(304, 3000, 4))  # all the way
    for j in set(range(3)) - {kept}:
        dropped_at = min(step for step, active in s[f"selector/active/{j}"] if active == 0.0)
        assert 300 < dropped_at < 3000
        assert 0 < summary["agent_updates"][j] < summary["agent_updates"][kept]
        assert max(step for step, _ in s[f"agents/{j}/losses/td_loss"]) <= dropped_at


def test_one_network_alone_is_the_same_run_with_or_without_the_shared_memory(tmp_path):
    """With one agent the shared memory is its own: the default and --no-share-replay agree
    on every scalar but the clock's."""
    runs = {}
    for name, flags in {"shared": [], "own": ["--no-share-replay"]}.items():
        proc = _run("--env-id", ENV_ID, *TINY, "--total-timesteps", "1500", "--architectures", "minatar_tiny",
                    "--runs-dir", str(tmp_path), "--run-name", name, *flags)
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs[name] = {tag: v for tag, v in _scalars(tmp_path / name).items() if tag != "charts/SPS"}
    assert len(runs["own"]["agents/0/losses/td_loss"]) > 10
    assert runs["shared"] == runs["own"]


def test_defaults_follow_the_kind_of_game():
    args, agents = dqn.parse_args(["--env-id", ENV_ID])
    assert (args.buffer_size, args.learning_starts, args.architecture) == (100_000, 5_000, "minatar")
    assert [label for label, _, _ in agents] == ["minatar", "minatar_deep", "minatar_tiny"]
    args, agents = dqn.parse_args([])
    assert (args.buffer_size, args.learning_starts, args.architecture) == (1_000_000, 80_000, "nature")
    assert [label for label, _, _ in agents] == ["shallow", "nature", "tiny"]
    args, _ = dqn.parse_args(["--env-id", ENV_ID, "--learning-starts", "7", "--buffer-size", "99"])
    assert (args.buffer_size, args.learning_starts) == (99, 7)


def test_the_adaqn_rule_makes_one_network_everyone_target(tmp_path):
    # round robin drops no network, so every one trains to the end
    proc = _run("--env-id", "MinAtar/Asterix-v1", *TINY, "--share-replay", "--train-agents", "all",
                "--shared-target", "--selector", "round_robin", "--runs-dir", str(tmp_path))
    assert proc.returncode == 0, proc.stderr[-3000:]
    (run_name,) = os.listdir(tmp_path)
    summary = json.loads((tmp_path / run_name / "summary.json").read_text())
    # a choice at every refresh after the learning start, on the run's clock (the steps before
    # the current one: 0 .. 2999): 400, 600, .., 2800
    refreshes = len(range(400, 3000, 200))
    assert sum(summary["shared_target_choices"]) == refreshes
    s = _scalars(tmp_path / run_name)
    owners = [int(v) for _, v in s["charts/shared_target"]]
    assert [owners.count(j) for j in range(3)] == summary["shared_target_choices"]
    # every agent trained at every 4th run step once learning started, the last at run step
    # 2,996, so each learned from the memory's first 2,997 transitions, whoever played them
    assert summary["agent_updates"] == [len(range(304, 3000, 4))] * 3
    assert summary["agent_learned_steps"] == [2997] * 3


def test_a_shared_target_is_the_lowest_loss_network_and_is_used_by_all(tmp_path):
    args, specs = dqn.parse_args(["--env-id", ENV_ID, *TINY[:-2], "--share-replay", "--train-agents", "all",
                                  "--shared-target"])
    agents = [dqn.DQNBaseAgent(i, a, torch.device("cpu"), 3, None, (4, 10, 10)) for i, (_, _, a) in enumerate(specs)]
    shared = dqn_shared_replay.SharedReplay(agents, lambda j: j != 2, args.buffer_size, "all", shared_target=True)
    for agent, loss in zip(agents, (0.5, 0.2, 0.1)):  # agent 2 has the lowest, but is no longer live
        agent.td_loss_sum.fill_(loss)

    class Writer:
        def add_scalar(self, *a):
            pass
    shared.choose_target(0, Writer())
    assert shared.target_owner == 1 and all(a.target_source is agents[1] for a in agents)
    assert all(float(a.td_loss_sum) == 0 for a in agents) and shared.target_choices == [0, 1, 0]
    # every agent's TD target now comes from agent 1's target network
    obs, _ = agents[0].env.reset(seed=0)
    agents[0].rb.start_episode(obs)
    for _ in range(40):
        obs, r, term, trunc, _ = agents[0].env.step(0)
        agents[0].rb.add(obs, 0, float(r), term, trunc)
        if term or trunc:
            obs, _ = agents[0].env.reset()
            agents[0].rb.start_episode(obs)
    calls = []
    hook = agents[1].target_network.register_forward_hook(lambda *a: calls.append(1))
    own = agents[0].target_network.register_forward_hook(lambda *a: calls.append(0))
    agents[0].gradient_step(0, Writer(), log=False)
    hook.remove(), own.remove()
    assert calls == [1]
    for agent in agents:
        agent.close()


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.mark.parametrize("argv, needle", [
    (["--env-id", ENV_ID, "--architectures", "nature", "minatar"],
     "architecture 'nature' is not for MinAtar/Breakout-v1, a MinAtar game; valid there: minatar, minatar_deep, "
     "minatar_tiny"),
    (["--architectures", "minatar"],
     "architecture 'minatar' is not for BreakoutNoFrameskip-v4, an Atari game; valid there: shallow, nature, tiny"),
    (["--env-id", ENV_ID, "--agents", "architecture=tiny"], "agent 0 (tiny): architecture 'tiny' is not for"),
    (["--env-id", ENV_ID, "--capture-video"], "--capture-video records Atari screens"),
    (["--env-id", "MinAtar/Pong-v1"], "the MinAtar games are MinAtar/<Asterix|Breakout|Freeway|Seaquest|SpaceInvaders>-v1"),
    (["--env-id", "CartPole-v1"], "CartPole-v1 is not an Atari or MinAtar game; this script trains DQN on Atari games"),
    (["--env-id", ENV_ID, "--train-agents", "acting", "--shared-target"],
     "--shared-target needs the shared memory with --train-agents all (the default)"),
    (["--env-id", ENV_ID, "--shared-target", "--agents",
      "architecture=minatar", "architecture=minatar_tiny,train_frequency=2"],
     "they differ in train_frequency (2, 4)"),
])
def test_the_other_kind_of_game_is_refused_in_one_line(argv, needle, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        dqn.main([*argv, "--runs-dir", str(tmp_path), "--no-progress"])
    assert exc.value.code == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith("error: ") and needle in line, line
    assert not os.listdir(tmp_path)


def test_the_benchmark_scores_a_cell_and_its_replays_are_exact(tmp_path):
    """scripts/minatar_benchmark.py on one tiny cell: its five real runs traced and scored, and
    the replay of independent agents from the solo traces equal to a real run of them."""
    import minatar_benchmark as bench

    flags = ["--learning-starts", "300", "--buffer-size", "2000", "--batch-size", "8", "--target-network-frequency",
             "200"]
    args = bench.Args(games=["MinAtar/Breakout-v1"], seeds=[2], runs=True, total_timesteps=1000, extra_flags=flags,
                      runs_dir=str(tmp_path / "runs"), traces_dir=str(tmp_path / "traces"),
                      out=str(tmp_path / "scores.json"), reps=50, figure=str(tmp_path / "curves.png"))
    bench.main(args)
    result = json.loads((tmp_path / "scores.json").read_text())
    (cell,) = result["cells"]
    assert set(cell["raw"]) == set(bench.setups())
    (group,) = result["default_paired_by_group"].values()
    assert set(group) == {f"{bench.DEFAULT} minus {k}" for k in ("minatar alone", "best alone", "independent agents")}
    expected = cell["score"][bench.DEFAULT] - cell["score"]["independent agents"]
    assert group[f"{bench.DEFAULT} minus independent agents"]["mean"] == pytest.approx(expected)
    ((mine, reference),) = result["default_and_reference_raw_by_group"]["seeds 1-3"].values()
    assert (mine, reference) == (cell["raw"][bench.DEFAULT], cell["raw"]["minatar alone"])
    alone = [cell["score"][s] for s in bench.SOLO]
    assert min(alone) == 0.0 and (max(alone) == 1.0 or max(alone) == 0.0)
    assert os.path.getsize(tmp_path / "curves.png") > 10_000
    # a run that is not repeated: its trace is there
    assert os.path.exists(bench.trace_file(args, "AdaQN rule", "MinAtar/Breakout-v1", 2))
    # without AdaQN's run the cell is still scored, and AdaQN's rows say nothing of it
    os.remove(bench.trace_file(args, "AdaQN rule", "MinAtar/Breakout-v1", 2))
    partial = bench.score(args)
    (cell,) = partial["cells"]
    assert "AdaQN rule" not in cell["raw"] and cell["raw"] == {k: v for k, v in result["cells"][0]["raw"].items()
                                                               if k != "AdaQN rule"}
    assert "AdaQN rule" not in partial["iqm"]["seeds 1-3"] and partial["raw_means"]["MinAtar/Breakout-v1"]["AdaQN rule"] is None
    assert not any(name.startswith("AdaQN rule") for name in partial["paired"])
    assert "| AdaQN rule | – |" in bench.markdown(partial, args)

    real = _run("--env-id", "MinAtar/Breakout-v1", "--seed", "2", "--total-timesteps", "1000", *flags,
                "--torch-threads", "1", "--no-progress", "--runs-dir", str(tmp_path / "real"), "--no-share-replay")
    assert real.returncode == 0, real.stderr[-2000:]
    (name,) = os.listdir(tmp_path / "real")
    import csv
    with open(tmp_path / "real" / name / "rounds.csv") as f:
        real_rounds = [(int(r["agent"]), int(r["global_step"]), float(r["episodic_return"])) for r in csv.DictReader(f)]
    solo = [bench.grid.read_run_trace(bench.trace_file(args, s, "MinAtar/Breakout-v1", 2))[1] for s in bench.SOLO]
    replayed, _, _ = bench.grid.replay(bench.REPLAYED["independent agents"], solo, "MinAtar/Breakout-v1", 2, args, build=bench.build_dqn_selector)
    assert [(r["agent"], r["global_step"], r["episodic_return"]) for r in replayed] == real_rounds
    assert len({a for a, _, _ in real_rounds}) > 1  # the replay had to follow a real choice between networks


@pytest.mark.parametrize("skip", [["minatar alone"], ["shared memory, all train"], ["AdaQN"]])
def test_the_benchmark_refuses_to_skip_what_every_cell_needs(tmp_path, skip, capsys):
    import minatar_benchmark as bench

    with pytest.raises(SystemExit) as exc:
        bench.main(bench.Args(skip=skip, runs=True, runs_dir=str(tmp_path / "runs"), traces_dir=str(tmp_path / "traces")))
    assert "--skip takes 'AdaQN rule'" in str(exc.value) and repr(skip[0]) in str(exc.value)
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize("rule", [[], ["--shared-target"]])
def test_learner_threads_give_the_numbers_of_one(tmp_path, rule):
    """--train-agents all with the agents' gradient steps in three threads: the run of one thread.
    Round robin drops no one, so all three train side by side to the end."""
    runs = {}
    for threads in ("1", "3"):
        proc = _run("--env-id", "MinAtar/Breakout-v1", *TINY, "--total-timesteps", "1500", "--selector", "round_robin",
                    "--share-replay", "--train-agents", "all", *rule, "--learner-threads", threads,
                    "--runs-dir", str(tmp_path / threads))
        assert proc.returncode == 0, proc.stderr[-2000:]
        (name,) = os.listdir(tmp_path / threads)
        run_dir = tmp_path / threads / name
        scalars = _scalars(run_dir)
        scalars.pop("charts/SPS")
        runs[threads] = ((run_dir / "rounds.csv").read_text(), scalars)
    assert runs["1"][0] == runs["3"][0]
    assert runs["1"][1].keys() == runs["3"][1].keys() and any("td_loss" in tag for tag in runs["1"][1])
    for tag, points in runs["1"][1].items():
        assert runs["3"][1][tag] == points, tag
