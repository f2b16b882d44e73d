"""What CleanRL users reach for: --track (W&B, offline), evaluating the kept agent, videos.

Every run is real (Pusher-v5, Breakout) with a tiny budget. The W&B runs are offline: their
transaction log (run-<id>.wandb) is read back record by record, so the test checks what W&B
would receive, not only that files exist.
"""

from __future__ import annotations

import csv
import glob
import json
import os
import struct
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
wandb_pb = pytest.importorskip("wandb.proto.wandb_internal_pb2")

PPO = [os.path.join(ROOT, "ppo_mujoco_modsel.py"), "--env-id", "Pusher-v5", "--learning-rates", "1e-3", "1e-4",
       "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2"]
DQN = [os.path.join(ROOT, "dqn_atari_modsel.py"), "--architectures", "tiny", "tiny", "--buffer-size", "2000",
       "--learning-starts", "100", "--torch-threads", "1", "--batch-size", "8"]
EVALUATE = os.path.join(ROOT, "scripts", "evaluate.py")


def run(cmd: list[str], cwd, env=None, timeout=600) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", **(env or {})}
    return subprocess.run([sys.executable, *cmd], capture_output=True, text=True, timeout=timeout, cwd=str(cwd),
                          env=full_env)


def wandb_records(path: str) -> list:
    """The records of a W&B transaction log: a 7-byte header, then LevelDB-style 32 KiB blocks
    of chunks (crc32, length, type: full, first, middle, last), each record a protobuf."""
    data = open(path, "rb").read()
    assert data[:4] == b":W&B"
    pos, block, chunks, partial = 7, 32768, [], b""
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if length == 0 and kind == 0:
            pos += left
            continue
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind == 1:
            chunks.append(chunk)
        elif kind == 2:
            partial = chunk
        elif kind == 3:
            partial += chunk
        elif kind == 4:
            chunks.append(partial + chunk)
    records = []
    for chunk in chunks:
        record = wandb_pb.Record()
        record.ParseFromString(chunk)
        records.append(record)
    return records


def read_wandb(run_dir) -> dict:
    """Config, display name, id, synced history and summary of the offline W&B run(s) of
    run_dir (in ./wandb of the folder the run started in, its parent here)."""
    out = {"runs": [], "config": {}, "history": {}, "summary": {}}
    run_id = open(os.path.join(str(run_dir), "wandb_run_id")).read().strip()
    pattern = os.path.join(os.path.dirname(str(run_dir)), "wandb", f"offline-run-*-{run_id}", f"run-{run_id}.wandb")
    for path in sorted(glob.glob(pattern)):
        for r in wandb_records(path):
            kind = r.WhichOneof("record_type")
            if kind == "run":
                out["runs"].append((r.run.run_id, r.run.display_name, r.run.project))
                out["config"].update({i.key: json.loads(i.value_json) for i in r.run.config.update})
            elif kind == "config":
                out["config"].update({i.key: json.loads(i.value_json) for i in r.config.update})
            elif kind == "history":
                row = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in r.history.item}
                for key, value in row.items():
                    out["history"].setdefault(key, []).append((row.get("global_step"), value))
            elif kind == "summary":
                out["summary"].update({i.key or "/".join(i.nested_key): json.loads(i.value_json)
                                       for i in r.summary.update if i.key or i.nested_key})
    return out


def read_rounds(run_dir) -> list[dict]:
    with open(os.path.join(str(run_dir), "rounds.csv")) as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------------------
# --track


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_track_offline_syncs_config_scalars_and_summary(tmp_path, algo):
    command = PPO + ["--total-timesteps", "3000"] if algo == "ppo" else DQN + ["--total-timesteps", "800"]
    proc = run(command + ["--track", "--wandb-project-name", "modsel-test", "--runs-dir", str(tmp_path),
                          "--run-name", f"tracked-{algo}", "--no-progress", "--no-cuda"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = tmp_path / f"tracked-{algo}"
    tracked = read_wandb(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    (run_id, name, project), = tracked["runs"]
    assert name == f"tracked-{algo}" and project == "modsel-test"
    assert run_id == (run_dir / "wandb_run_id").read_text().strip()
    config = tracked["config"]
    assert config["env_id"] == summary["args"]["env_id"] and config["seed"] == 1
    assert config["agent_labels"] == summary["agent_labels"]
    assert config["total_timesteps"] == summary["args"]["total_timesteps"]
    # every TensorBoard scalar reaches W&B: the selector's choices and returns, round for round
    rounds = read_rounds(run_dir)
    synced = [v for _, v in tracked["history"]["charts/episodic_return"]]
    np.testing.assert_allclose(synced, [float(r["episodic_return"]) for r in rounds], rtol=1e-6)
    assert [int(v) for _, v in tracked["history"]["selector/agent"]] == [int(r["agent"]) for r in rounds]
    assert "selector/fraction/1" in tracked["history"]
    # summary.json's figures are the W&B summary
    assert tracked["summary"]["run/recommended_agent"] == summary["recommended_agent"]
    assert tracked["summary"]["run/global_step"] == summary["global_step"]
    assert tracked["summary"]["run/fraction/0"] == pytest.approx(summary["agents"][0]["fraction"])
    assert tracked["summary"]["run/separated"] == summary["certainty"]["separated"]


def test_track_resume_continues_the_same_wandb_run(tmp_path):
    command = PPO + ["--total-timesteps", "6000", "--runs-dir", str(tmp_path), "--run-name", "r", "--no-progress",
                     "--no-cuda", "--checkpoint-every", "0.2", "--track"]
    env = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true"}
    # SIGTERM at a chosen step, as a scheduler sends it
    proc = subprocess.run([sys.executable, *command], capture_output=True, text=True, cwd=str(tmp_path),
                          env={**env, "MODSEL_SIGNAL_AT_STEP": "SIGTERM@2500"}, timeout=300)
    assert proc.returncode == 75, proc.stderr[-2000:]
    resumed = run([PPO[0], "--resume", str(tmp_path / "r"), "--no-progress"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    tracked = read_wandb(tmp_path / "r")
    ids = {run_id for run_id, _, _ in tracked["runs"]}
    assert len(tracked["runs"]) == 2 and ids == {(tmp_path / "r" / "wandb_run_id").read_text().strip()}
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert tracked["summary"]["run/global_step"] == summary["global_step"] == 6000


def test_track_without_wandb_is_one_line(tmp_path):
    fake = tmp_path / "no_wandb" / "wandb"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('No module named wandb')\n")
    proc = run(PPO + ["--total-timesteps", "1000", "--track", "--runs-dir", str(tmp_path / "runs")], tmp_path,
               env={"PYTHONPATH": str(tmp_path / "no_wandb")})
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: --track needs wandb: pip install wandb"
    assert not (tmp_path / "runs").exists()  # refused before anything was written


# ---------------------------------------------------------------------------------------
# evaluation of the kept agent


@pytest.fixture(scope="module")
def trained_ppo_run(tmp_path_factory):
    """Pusher-v5, two rates, 20k steps, --save-model and --eval-episodes 3 at the end."""
    folder = tmp_path_factory.mktemp("ppo_eval")
    proc = run(PPO + ["--total-timesteps", "20000", "--save-model", "--eval-episodes", "3", "--runs-dir",
                      str(folder), "--run-name", "run", "--no-progress", "--no-cuda"], folder)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return folder / "run"


def test_eval_episodes_at_the_end_of_a_run(trained_ppo_run):
    summary = json.loads((trained_ppo_run / "summary.json").read_text())
    result = json.loads((trained_ppo_run / "eval.json").read_text())
    assert summary["eval"]["episodes"] == result["episodes"] == len(result["returns"]) == 3
    assert result["agent"] == summary["recommended_agent"] and result["policy"] == "the mean action"
    assert summary["eval"]["mean"] == pytest.approx(np.mean(result["returns"]))
    # how sure the recommendation is: in summary.json and TensorBoard
    certainty = summary["certainty"]
    assert certainty["recommended"] == summary["recommended_agent"] and isinstance(certainty["separated"], bool)
    assert certainty["verdict"].startswith("the recommendation is")
    # "untested" is judged on the agents' environment steps, which the run knows
    assert "steps is untested" in certainty["rule"] and isinstance(certainty["untested"], list)
    assert certainty["separated"] == (not certainty["contenders"] and not certainty["untested"])
    # the pointer names a section that docs/results.md has
    section = certainty["how_often_right"].split("'")[1]
    results_md = os.path.join(ROOT, "docs", "results.md")
    assert f"### {section}," in open(results_md).read()
    acc = ea.EventAccumulator(str(trained_ppo_run), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    assert [e.value for e in acc.Scalars("selector/separated")] == [float(certainty["separated"])]


def test_evaluate_script_is_reproducible_and_logs(trained_ppo_run, capsys):
    first = run([EVALUATE, str(trained_ppo_run), "--eval-episodes", "4", "--seed", "7"], trained_ppo_run)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "eval:" in first.stdout and "±" in first.stdout
    a = json.loads((trained_ppo_run / "eval.json").read_text())
    # the command line once; the rest in this process (each subprocess would pay torch's import again)
    import evaluate

    evaluate.main([str(trained_ppo_run), "--eval-episodes", "4", "--seed", "7"])
    b = json.loads((trained_ppo_run / "eval.json").read_text())
    assert a["returns"] == b["returns"] and len(a["returns"]) == 4  # the same seed, the same episodes
    evaluate.main([str(trained_ppo_run), "--eval-episodes", "4", "--seed", "8"])
    assert json.loads((trained_ppo_run / "eval.json").read_text())["returns"] != a["returns"]
    # the same agent, played by the run itself with the run's own evaluation seed, matches too
    in_run = json.loads((trained_ppo_run / "summary.json").read_text())["eval"]
    evaluate.main([str(trained_ppo_run), "--eval-episodes", "3"])
    assert json.loads((trained_ppo_run / "eval.json").read_text())["mean"] == pytest.approx(in_run["mean"], abs=1e-9)
    assert capsys.readouterr().out.count("eval:") == 3
    acc = ea.EventAccumulator(str(trained_ppo_run), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    assert "eval/episodic_return" in acc.Tags()["scalars"]


def test_load_agent_in_two_lines_and_stochastic_play(trained_ppo_run):
    from evaluation import load_agent

    agent = load_agent(str(trained_ppo_run), agent=1)
    assert agent.label == "lr=0.0001" and agent.env_id == "Pusher-v5"
    greedy = agent.play(2, seed=3)
    sampled = agent.play(2, seed=3, stochastic=True)
    assert len(greedy) == len(sampled) == 2 and greedy != sampled
    env = agent.make_env(seed=0)
    obs, _ = env.reset(seed=0)
    action = agent.act(obs)
    assert action.shape == env.action_space.shape and np.all(np.isfinite(action))


def test_evaluate_dqn_run(tmp_path):
    proc = run(DQN + ["--total-timesteps", "1500", "--save-model", "--runs-dir", str(tmp_path), "--run-name", "d",
                      "--no-progress", "--no-cuda"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = run([EVALUATE, str(tmp_path / "d"), "--eval-episodes", "2", "--agent", "1"], tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    (kept,) = (tmp_path / "d" / "evals").glob("eval_agent1_mean_seed*_2ep.json")
    data = json.loads(kept.read_text())
    assert data["episodes"] == 2 and data["agent"] == 1 and data["policy"] == "epsilon-greedy, epsilon 0.05"
    assert all(r >= 0 for r in data["returns"])  # Breakout scores


@pytest.mark.parametrize("damage", ["missing", "truncated"])
def test_a_missing_or_damaged_model_is_one_line(trained_ppo_run, tmp_path, damage):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(trained_ppo_run, copy)
    model = copy / "recommended_agent.cleanrl_model"
    if damage == "missing":
        model.unlink()
    else:
        model.write_bytes(model.read_bytes()[:100])
    proc = run([EVALUATE, str(copy)], tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(model) in lines[0]


# ---------------------------------------------------------------------------------------
# videos


def frame_count(path: str) -> int:
    import cv2

    capture = cv2.VideoCapture(path)
    frames = 0
    while capture.read()[0]:
        frames += 1
    capture.release()
    return frames


def _mujoco_can_render() -> bool:
    import ctypes.util

    return bool(os.environ.get("DISPLAY") or ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa"))


@pytest.mark.parametrize("algo", [
    pytest.param("ppo", marks=pytest.mark.skipif(not _mujoco_can_render(), reason="MuJoCo needs a display, EGL or OSMesa")),
    "dqn"])
def test_capture_video_writes_playable_mp4(tmp_path, algo):
    # PPO: one agent and one 100-step Pusher game, the least that makes a video (rendering and
    # writing each recorded game is what costs the time here)
    ppo_one_game = [PPO[0], "--env-id", "Pusher-v5", "--learning-rates", "1e-3", "--total-timesteps", "100",
                    "--no-shared-policy"]
    command = ppo_one_game if algo == "ppo" else DQN + ["--total-timesteps", "600"]
    proc = run(command + ["--capture-video", "--runs-dir", str(tmp_path), "--run-name", "v", "--no-progress",
                          "--no-cuda"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rounds = read_rounds(tmp_path / "v")
    first = next(r for r in rounds if r["agent"] == "0")
    videos = sorted(glob.glob(str(tmp_path / "v" / "videos" / "agent_0" / "*.mp4")))
    assert videos, os.listdir(tmp_path / "v")
    frames = frame_count(videos[0])
    length = int(first["episodic_length"])
    if algo == "ppo":
        assert length <= frames <= length + 1  # a frame per step (and the reset's)
    else:
        # RecordVideo sits under max-and-skip: 4 emulator frames per agent step, more for no-ops and lives
        assert frames >= 4 * length


class _CreatesAFile:
    """A pickled object whose loading would create a file: what a malicious model file does."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return open, (self.path, "w")


def test_a_model_file_holds_tensors_and_plain_data_and_one_carrying_code_is_refused(trained_ppo_run, tmp_path):
    import torch

    for path in glob.glob(str(trained_ppo_run / "*.cleanrl_model")):
        torch.load(path, weights_only=True)  # loads as it is: nothing in it needs more
    evil = tmp_path / "evil"
    evil.mkdir()
    created = tmp_path / "created_by_the_model_file"
    payload = torch.load(str(trained_ppo_run / "recommended_agent.cleanrl_model"), weights_only=True)
    torch.save({**payload, "extra": _CreatesAFile(str(created))}, str(evil / "recommended_agent.cleanrl_model"))
    proc = run([EVALUATE, str(evil)], tmp_path)
    assert proc.returncode == 2 and not created.exists()
    assert proc.stderr.count("\n") == 1 and "refused, nothing in it was run" in proc.stderr and "io.open" in proc.stderr


def test_a_model_file_from_before_with_numpy_arrays_loads_says_how_to_convert_and_converts(trained_ppo_run, tmp_path):
    import shutil

    import torch

    old = tmp_path / "old"
    shutil.copytree(trained_ppo_run, old)
    path = old / "recommended_agent.cleanrl_model"
    payload = torch.load(str(path), weights_only=True)
    rms = payload["obs_rms"]
    payload["obs_rms"] = {"mean": rms["mean"].numpy(), "var": rms["var"].numpy(), "count": np.float64(rms["count"])}
    torch.save(payload, str(path))  # as files were written before: numpy arrays inside
    with pytest.raises(Exception):
        torch.load(str(path), weights_only=True)
    before = run([EVALUATE, str(old), "--eval-episodes", "2", "--seed", "5"], tmp_path)
    assert before.returncode == 0, before.stderr[-2000:]
    assert before.stderr.count("\n") == 1 and f"scripts/evaluate.py {old} --convert" in before.stderr
    returns_before = json.loads((old / "eval.json").read_text())["returns"]
    converted = run([EVALUATE, str(old), "--convert"], tmp_path)
    assert converted.returncode == 0 and "converted 2 model file(s)" in converted.stdout
    torch.load(str(path), weights_only=True)
    after = run([EVALUATE, str(old), "--eval-episodes", "2", "--seed", "5"], tmp_path)
    assert after.returncode == 0 and after.stderr == ""
    assert json.loads((old / "eval.json").read_text())["returns"] == returns_before  # the same agent
