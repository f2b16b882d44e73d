#!/usr/bin/env python3
"""Throughput of dqn_atari_modsel.py (the DQN part of scripts/bench_throughput.py).

Runs, one after the other on this machine, each as its own process (as a user would):
  (a) the three architectures under d3rb, independent agents (--no-share-replay, the paper's);
  (b) `nature` alone (`--selector fixed`);
  (m) the equal-architecture-mix baseline: each architecture alone, for exactly the steps
      it got in (a), with the same epsilon schedule (exploration fraction rescaled so the
      decay lasts the same 10% of the full budget) and the same learning start; its time
      is the sum of the three solo times, so (a) / (m) is the cost of the mechanism itself
      (the selector, M agents in one process, switching between them) at equal work;
  (a16), (b16) the same as (a) and (b) with --bf16 (bfloat16 autocast), unless --skip-bf16;
  (sa), (sl) the three under the script's default selector with one shared memory,
      --train-agents acting (sa) and all (sl, the script's default command): the cost of one
      shared memory, and of every agent learning every train_frequency steps, over (a) and over
      (b), unless --skip-sharing;
  (c) CleanRL's dqn_atari.py on the same settings, for reference: run here when
      --cleanrl-script points to a working copy of it (its own `SPS:` print, last line), else
      a reference figure given with --cleanrl-sps (default 120).
      docs/speed.md says how to set that copy up; it is not part of this repository.
SPS is each run's own figure (summary.json: steps / wall time of the training loop, like
CleanRL's SPS print).  Per agent, (a)'s summary also gives the SPS inside that agent's games,
set beside the same architecture's solo SPS in (m): where the mechanism loses time shows there.  It also measures the replay memory's bytes per stored transition:
the resident-memory growth of a FrameReplayBuffer while it is filled with real Breakout
frames, divided by the transitions stored, and the milliseconds of one nature gradient step
(batch 32, this process, --torch-threads threads) in float32 and bf16, beside a replica of
CleanRL's step (float32 input, default memory layout, the per-parameter Adam).

    python scripts/bench_throughput_dqn.py              # the default settings
    python scripts/bench_throughput_dqn.py --steps 10000 --learning-starts 2000 --buffer-size 10000

--minatar runs, on a MinAtar game instead, the MinAtar networks' set-ups side by side: (r) the
reference network `minatar` alone, (i) independent agents over the three (--no-share-replay),
(sl) the default, one shared memory that all three train on, their gradient steps side by side
in the learner threads (and (sl1) in one thread), (q) AdaQN's rule on it (--shared-target);
each one's wall time over (r)'s.

    python scripts/bench_throughput_dqn.py --minatar --steps 30000 --learning-starts 5000 --torch-threads 1

--bf16-pairs N runs only (b) and (b16), alternately, N times each (b, b16, b, b16, ...), and
gives each pair's wall-time ratio (b16) / (b), their median and range: on a busy machine the
two runs of a pair see about the same load, so the ratio is steadier than either time.

    python scripts/bench_throughput_dqn.py --steps 6000 --learning-starts 1000 --buffer-size 6000 \
        --torch-threads 1 --bf16-pairs 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "dqn_atari_modsel.py")
ARCHS = ["shallow", "nature", "tiny"]


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def run_script(label: str, extra: list[str], opts, runs_dir: str) -> dict:
    cmd = [
        sys.executable, SCRIPT, "--env-id", opts.env_id, "--seed", str(opts.seed), "--no-progress",
        "--learning-starts", str(opts.learning_starts), "--buffer-size", str(opts.buffer_size),
        "--torch-threads", str(opts.torch_threads), "--runs-dir", os.path.join(runs_dir, label), "--no-cuda",
        *extra,
    ]
    load = load_average()
    t0 = time.time()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"error: {label} failed: {proc.stderr.strip().splitlines()[-1:]}")
    (run,) = os.listdir(os.path.join(runs_dir, label))
    with open(os.path.join(runs_dir, label, run, "summary.json")) as f:
        summary = json.load(f)
    summary["_process_s"] = time.time() - t0
    summary["_load_before"] = load
    print(f"  {label:<28} {summary['global_step']:>7,} steps  {summary['wall_time_s']:7.1f} s  "
          f"{summary['sps']:6.1f} SPS  gradient step {gradient_ms_text(summary)} ms  (load before: {load})", flush=True)
    return summary


def gradient_ms_text(summary: dict) -> str:
    """Each agent's mean gradient step inside the run, in ms (summary.json's gradient_step_ms)."""
    return "/".join("-" if ms is None else f"{ms:.1f}" for ms in summary["gradient_step_ms"])


def run_cleanrl(opts, workdir: str) -> dict:
    """CleanRL's dqn_atari.py on the same settings: its last `SPS:` print, and the load before."""
    cmd = [opts.cleanrl_python, opts.cleanrl_script, "--env-id", opts.env_id, "--seed", str(opts.seed),
           "--total-timesteps", str(opts.steps), "--learning-starts", str(opts.learning_starts),
           "--buffer-size", str(opts.buffer_size), "--no-cuda"]
    # CleanRL leaves torch's thread count alone; give it the same count as our runs
    env = {**os.environ, "OMP_NUM_THREADS": str(opts.torch_threads)}
    load = load_average()
    proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, env=env)
    sps = [line.split()[1] for line in proc.stdout.splitlines() if line.startswith("SPS:")]
    if proc.returncode != 0 or not sps:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"error: CleanRL's run failed (rc {proc.returncode}): {tail}")
    print(f"  {'(c) CleanRL dqn_atari.py':<28} {opts.steps:>7,} steps  {'':>9}  {float(sps[-1]):6.1f} SPS   "
          f"(load before: {load})", flush=True)
    return {"sps": float(sps[-1]), "_load_before": load}


def measure_bytes_per_transition(capacity: int = 20000, env_id: str = "BreakoutNoFrameskip-v4") -> dict:
    """Resident-memory growth while a FrameReplayBuffer fills with real frames."""
    import numpy as np
    import dqn_atari_modsel as dqn

    def rss() -> int:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
        raise RuntimeError("no VmRSS")

    # real frames first (a few games of random play), recorded as (frame, new_episode) steps
    env = dqn.make_env(env_id, 0)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    steps = [(obs[-1].copy(), True, 0, 0.0, False)]
    while len(steps) < 3000:
        a = int(rng.integers(env.action_space.n))
        nxt, r, term, trunc, _ = env.step(a)
        steps.append((nxt[-1].copy(), False, a, float(np.sign(r)), bool(term or trunc)))
        if term or trunc:
            nxt, _ = env.reset()
            steps.append((nxt[-1].copy(), True, 0, 0.0, False))
    env.close()

    before = rss()
    rb = dqn.FrameReplayBuffer(capacity, rng=np.random.default_rng(0))
    k = 0
    while rb.head < capacity:
        frame, start, a, r, done = steps[k % len(steps)]
        k += 1
        if start:
            rb.start_episode(frame)
        elif rb.cur_episode >= 0:
            rb.add(frame, a, r, done, False)
    rb.sample(32)
    after = rss()
    episodes = rb.cur_episode + 1
    return {
        "transitions": len(rb),
        "episodes": episodes,
        "rss_growth_bytes": after - before,
        "measured_bytes_per_transition": (after - before) / len(rb),
        "allocated_bytes_per_transition": rb.nbytes / len(rb),
        "nominal_bytes_per_transition": dqn.FrameReplayBuffer.bytes_per_transition(),
        "cleanrl_bytes_per_transition": 4 * 84 * 84,  # SB3 buffer, optimize_memory_usage: one 4x84x84 stack
    }


def measure_grad_step_ms(threads: int, reps: int = 60) -> dict:
    """Median wall time of one nature gradient step: this project's (DQNBaseAgent.train on a
    filled replay memory) in float32 and bf16, and a replica of CleanRL's update."""
    import numpy as np
    import torch
    import dqn_atari_modsel as dqn

    torch.set_num_threads(threads)

    class Quiet:
        def add_scalar(self, *a, **k):
            pass

    def timed(step) -> float:
        for _ in range(5):
            step()
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            step()
            times.append(time.perf_counter() - t0)
        return 1000 * float(np.median(times))

    out = {}
    rng = np.random.default_rng(0)
    for precision in ("float32", "bf16"):
        if precision == "bf16" and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            continue
        argv = ["--architectures", "nature", "--no-cuda", "--buffer-size", "2000"] + (["--bf16"] if precision == "bf16" else [])
        _, specs = dqn.parse_args(argv)
        agent = dqn.DQNBaseAgent(0, specs[0][2], torch.device("cpu"), 4)
        agent.rb.start_episode(rng.integers(0, 255, (84, 84), dtype=np.uint8))
        for _ in range(1500):
            agent.rb.add(rng.integers(0, 255, (84, 84), dtype=np.uint8), int(rng.integers(4)), 0.0, False, False)
        out[precision] = timed(lambda: agent.gradient_step(0, Quiet(), log=False))
        agent.env.close()
    # CleanRL's update: float32 stacks as SB3's buffer gives them, default layout, torch's Adam
    q = dqn.QNetwork("nature", 4)
    target = dqn.QNetwork("nature", 4)
    opt = torch.optim.Adam(q.parameters(), lr=1e-4)
    obs = torch.as_tensor(rng.integers(0, 255, (32, 4, 84, 84)), dtype=torch.float32)
    nxt = torch.as_tensor(rng.integers(0, 255, (32, 4, 84, 84)), dtype=torch.float32)
    actions = torch.as_tensor(rng.integers(0, 4, (32, 1)))

    def cleanrl_step():
        with torch.no_grad():
            td_target = 0.99 * target(nxt).max(dim=1).values
        loss = torch.nn.functional.mse_loss(td_target, q(obs).gather(1, actions).squeeze())
        opt.zero_grad()
        loss.backward()
        opt.step()

    out["cleanrl_replica"] = timed(cleanrl_step)
    return out


ROWS = (("a", "(a) d3rb over shallow, nature, tiny, float32"), ("a16", "(a16) the same, --bf16"),
        ("b", "(b) nature alone, float32"), ("b16", "(b16) nature alone, --bf16"),
        ("sa", "(sa) shared memory, acting trains"), ("sl", "(sl) the default: shared memory, all train"))


def results_table(out: dict) -> str:
    """The runs as a markdown table: SPS, each agent's gradient step inside the run, the load
    average before the run; CleanRL's gradient step is its replica's, timed in this process."""
    lines = ["| run | SPS | gradient step, ms (per agent) | load average before (1 / 5 / 15 min) |",
             "|---|---:|---|---|"]
    for key, label in ROWS:
        if key in out:
            run = out[key]
            lines.append(f"| {label} | {run['sps']:.1f} | {gradient_ms_text(run)} | "
                         f"{run['_load_before'].replace(' ', ' / ')} |")
    if "cleanrl" in out:
        lines.append(f"| (c) CleanRL's dqn_atari.py, same settings | {out['cleanrl']['sps']:.1f} | "
                     f"{out['grad_step_ms']['cleanrl_replica']:.1f} (replica, alone) | "
                     f"{out['cleanrl']['_load_before'].replace(' ', ' / ')} |")
    return "\n".join(lines)


def cpu_description() -> tuple[str, set[str]]:
    """The first CPU's vendor, family, model and name, and its flags, from /proc/cpuinfo."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip():
                    break
                key, _, value = line.partition(":")
                info[key.strip()] = value.strip()
    except OSError:
        pass
    name = (f"{info.get('vendor_id', '?')} family {info.get('cpu family', '?')} model {info.get('model', '?')} "
            f"({info.get('model name', '?')})")
    return name, set(info.get("flags", "").split())


def bf16_pairs(opts) -> dict:
    """(b) and (b16) alternately, opts.bf16_pairs times each: wall-time ratios per pair."""
    pairs = []
    with tempfile.TemporaryDirectory(prefix="bench_dqn_pairs_") as tmp:
        for k in range(opts.bf16_pairs):
            runs = {}
            for key, extra in (("float32", []), ("bf16", ["--bf16"])):
                runs[key] = run_script(f"pair {k + 1} nature {key}", ["--total-timesteps", str(opts.steps),
                                       "--selector", "fixed", "--architectures", "nature", *extra], opts, tmp)
            pairs.append({key: {"wall_time_s": r["wall_time_s"], "sps": r["sps"], "_load_before": r["_load_before"]}
                          for key, r in runs.items()})
            pairs[-1]["ratio"] = runs["bf16"]["wall_time_s"] / runs["float32"]["wall_time_s"]
    ratios = sorted(p["ratio"] for p in pairs)
    mid = len(ratios) // 2
    median = ratios[mid] if len(ratios) % 2 else (ratios[mid - 1] + ratios[mid]) / 2
    cpu, flags = cpu_description()
    out = {"settings": vars(opts), "pairs": pairs, "ratio_median": median, "ratio_min": ratios[0],
           "ratio_max": ratios[-1], "cpu": cpu, "cpu_flags": sorted(flags & {"amx_bf16", "amx_tile", "avx512_bf16",
                                                                             "avx512f"}),
           "cpus": os.cpu_count(), "load_end": load_average()}
    print()
    print("| pair | float32 wall s | bf16 wall s | bf16 / float32 |")
    print("|---:|---:|---:|---:|")
    for k, p in enumerate(pairs, 1):
        print(f"| {k} | {p['float32']['wall_time_s']:.1f} | {p['bf16']['wall_time_s']:.1f} | {p['ratio']:.2f} |")
    print(f"bf16 / float32 wall time: median {median:.2f}, range {ratios[0]:.2f}-{ratios[-1]:.2f} over "
          f"{len(pairs)} pairs; CPU flags {' '.join(out['cpu_flags']) or 'none of amx/avx512'}; "
          f"load average at the end: {out['load_end']}")
    if opts.json:
        with open(opts.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


MINATAR_SETUPS = (("(r) minatar alone", ["--selector", "fixed", "--architectures", "minatar"]),
                  ("(i) independent agents", ["--no-share-replay"]),
                  ("(sl1) shared memory, all train, 1 thread", ["--share-replay", "--train-agents", "all",
                                                                "--learner-threads", "1"]),
                  ("(sl) the default: shared memory, all train", ["--share-replay", "--train-agents", "all"]),
                  ("(q) AdaQN rule", ["--share-replay", "--train-agents", "all", "--shared-target"]))


def minatar_throughput(opts) -> dict:
    """--minatar: each MinAtar set-up's run, one after the other, and its wall time over (r)'s."""
    out: dict = {"settings": vars(opts), "runs": {}}
    with tempfile.TemporaryDirectory(prefix="bench_dqn_") as tmp:
        for label, flags in MINATAR_SETUPS:
            run = run_script(label, ["--total-timesteps", str(opts.steps), *flags], opts, tmp)
            out["runs"][label] = {k: run[k] for k in ("sps", "wall_time_s", "gradient_step_ms", "agent_updates",
                                                      "_load_before")}
    reference = out["runs"][MINATAR_SETUPS[0][0]]["wall_time_s"]
    print()
    for label, run in out["runs"].items():
        ratio = run["wall_time_s"] / reference
        run["wall_over_reference"] = ratio
        print(f"{label:<42} {run['sps']:7.1f} SPS   wall time {ratio:.2f}x (r)   gradient steps "
              f"{sum(run['agent_updates']):,}")
    print(f"load average at the end: {load_average()}")
    if opts.json:
        with open(opts.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env-id", default="BreakoutNoFrameskip-v4")
    p.add_argument("--steps", type=int, default=30000, help="budget of each run (default 30,000)")
    p.add_argument("--learning-starts", type=int, default=5000)
    p.add_argument("--buffer-size", type=int, default=30000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--torch-threads", type=int, default=os.cpu_count() or 1,
                   help="torch threads of every run (default: all cores, the script's default)")
    p.add_argument("--cleanrl-sps", type=float, default=120.0,
                   help="CleanRL dqn_atari.py's SPS here when --cleanrl-script is not given (default: a reference figure of 120)")
    p.add_argument("--cleanrl-script", default=None,
                   help="a working copy of CleanRL's dqn_atari.py: run it on the same settings as (c)")
    p.add_argument("--cleanrl-python", default=sys.executable,
                   help="the Python that runs --cleanrl-script (a venv with its dependencies)")
    p.add_argument("--skip-mix", action="store_true", help="skip the equal-mix baseline (m)")
    p.add_argument("--skip-bf16", action="store_true", help="skip the --bf16 runs (a16) and (b16)")
    p.add_argument("--skip-sharing", action="store_true", help="skip the --share-replay runs (sa) and (sl)")
    p.add_argument("--bf16-pairs", type=int, default=0,
                   help="run only nature alone in float32 and --bf16, alternately, this many times each")
    p.add_argument("--minatar", action="store_true",
                   help="the MinAtar networks' set-ups instead (--env-id defaults to MinAtar/Breakout-v1)")
    p.add_argument("--json", default=None, help="also write the figures to this file")
    opts = p.parse_args(argv)
    if opts.minatar and opts.env_id == p.get_default("env_id"):
        opts.env_id = "MinAtar/Breakout-v1"
    if opts.cleanrl_script and not os.path.isfile(opts.cleanrl_script):
        p.error(f"--cleanrl-script {opts.cleanrl_script!r} is not a file; give the path of CleanRL's dqn_atari.py")

    print(f"DQN throughput: {opts.env_id}, {opts.steps:,} steps, learning starts {opts.learning_starts:,}, "
          f"buffer {opts.buffer_size:,}, torch threads {opts.torch_threads}, {os.cpu_count()} CPUs", flush=True)
    if opts.minatar:
        return minatar_throughput(opts)
    if opts.bf16_pairs:
        return bf16_pairs(opts)
    out: dict = {"settings": vars(opts)}
    with tempfile.TemporaryDirectory(prefix="bench_dqn_") as tmp:
        a = run_script("(a) d3rb shallow+nature+tiny, independent", ["--total-timesteps", str(opts.steps), "--selector",
                       "d3rb", "--architectures", *ARCHS, "--no-share-replay"], opts, tmp)
        b = run_script("(b) nature alone", ["--total-timesteps", str(opts.steps), "--selector", "fixed",
                       "--architectures", "nature"], opts, tmp)
        keep = ("sps", "wall_time_s", "global_step", "rounds", "gradient_step_ms", "_load_before")
        out["a"] = {k: a[k] for k in keep}
        out["a"]["agent_steps"] = [ag["steps"] for ag in a["agents"]]
        out["a"]["fractions"] = [ag["fraction"] for ag in a["agents"]]
        out["b"] = {k: b[k] for k in keep}
        out["a"]["agent_sps"] = [ag.get("sps") for ag in a["agents"]]
        if not opts.skip_bf16:
            a16 = run_script("(a16) d3rb, the three, independent, --bf16", ["--total-timesteps", str(opts.steps),
                             "--selector", "d3rb", "--architectures", *ARCHS, "--no-share-replay", "--bf16"], opts, tmp)
            b16 = run_script("(b16) nature alone, --bf16", ["--total-timesteps", str(opts.steps), "--selector",
                             "fixed", "--architectures", "nature", "--bf16"], opts, tmp)
            out["a16"] = {k: a16[k] for k in keep}
            out["b16"] = {k: b16[k] for k in keep}
        if not opts.skip_sharing:
            for key, mode in (("sa", "acting"), ("sl", "all")):
                run = run_script(f"({key}) shared memory, {mode}", ["--total-timesteps", str(opts.steps),
                                 "--architectures", *ARCHS, "--share-replay", "--train-agents", mode], opts, tmp)
                out[key] = {k: run[k] for k in keep + ("agent_updates", "replay_bytes")}
            out["default_wall_over_nature"] = out["sl"]["wall_time_s"] / b["wall_time_s"]
        if opts.cleanrl_script:
            cleanrl_dir = os.path.join(tmp, "cleanrl")
            os.makedirs(cleanrl_dir)
            out["cleanrl"] = run_cleanrl(opts, cleanrl_dir)
            out["cleanrl_sps"] = out["cleanrl"]["sps"]
        if not opts.skip_mix:
            mix_time = 0.0
            out["mix"] = []
            for ag in a["agents"]:
                n = ag["steps"]
                if n == 0:
                    continue
                frac = 0.10 * opts.steps / n  # the same epsilon decay length as in (a)
                s = run_script(f"(m) {ag['label']} alone, {n:,} steps",
                               ["--total-timesteps", str(n), "--selector", "fixed", "--architectures", ag["label"],
                                "--exploration-fraction", repr(frac)], opts, tmp)
                mix_time += s["wall_time_s"]
                out["mix"].append({"index": ag["index"], "label": ag["label"], "steps": n,
                                   "wall_time_s": s["wall_time_s"], "sps": s["sps"]})
            out["mix_sps"] = a["global_step"] / mix_time
    bpt = measure_bytes_per_transition(min(opts.buffer_size, 20000), opts.env_id)
    out["bytes"] = bpt
    out["grad_step_ms"] = measure_grad_step_ms(opts.torch_threads)
    out["load_end"] = load_average()

    print()
    shares = " ".join(f"{x / max(1, a['global_step']):.2f}" for x in out["a"]["agent_steps"])
    print(f"(a) d3rb over the three architectures: {a['sps']:.1f} SPS (step shares {shares})")
    print(f"(b) nature alone:                      {b['sps']:.1f} SPS")
    if "mix_sps" in out:
        r = a["sps"] / out["mix_sps"]
        print(f"(m) equal-mix baseline (solo runs of the same steps): {out['mix_sps']:.1f} SPS")
        print(f"    (a) / (m) = {r:.3f}   target >= 0.95  {'ok' if r >= 0.95 else 'MISSED'}")
        out["a_over_mix"] = r
        for solo in out["mix"]:
            ag = a["agents"][solo["index"]]
            if ag.get("sps"):
                print(f"    {ag['label']:<8} inside (a) {ag['sps']:6.1f} SPS   alone {solo['sps']:6.1f} SPS   "
                      f"ratio {ag['sps'] / solo['sps']:.3f}")
    print(f"    (a) / (b) = {a['sps'] / b['sps']:.3f}   (the small networks are cheaper than nature)")
    if "b16" in out:
        print(f"(a16) d3rb over the three, --bf16:     {out['a16']['sps']:.1f} SPS   (a16) / (a) = "
              f"{out['a16']['sps'] / a['sps']:.2f}")
        print(f"(b16) nature alone, --bf16:            {out['b16']['sps']:.1f} SPS   (b16) / (b) = "
              f"{out['b16']['sps'] / b['sps']:.2f}")
    for key, mode in (("sa", "acting"), ("sl", "all")):
        if key in out:
            print(f"({key}) shared memory, {mode:<6} train: {out[key]['sps']:.1f} SPS   ({key}) / (a) = "
                  f"{out[key]['sps'] / a['sps']:.2f}; gradient steps {sum(out[key]['agent_updates']):,} "
                  f"(a: {sum(a['agent_updates']):,}); replay {sum(out[key]['replay_bytes']) / 2**20:.0f} MiB "
                  f"(a: {sum(a['replay_bytes']) / 2**20:.0f} MiB)")
    if "default_wall_over_nature" in out:
        print(f"(sl), the default, over (b), nature alone: wall time {out['default_wall_over_nature']:.2f}x")
    measured = "cleanrl_sps" in out
    cleanrl = out["cleanrl_sps"] if measured else opts.cleanrl_sps
    rb_ = b["sps"] / cleanrl
    print(f"(c) CleanRL dqn_atari.py: {cleanrl:.1f} SPS ({'measured in this run' if measured else 'given, not measured'});"
          f"  (b) / (c) = {rb_:.2f}   target >= 1.2  {'ok' if rb_ >= 1.2 else 'MISSED'}")
    if measured:
        print(f"    against the reference figure of {opts.cleanrl_sps:.0f} SPS: "
              f"(b) / {opts.cleanrl_sps:.0f} = {b['sps'] / opts.cleanrl_sps:.2f}")
    if "b16" in out:
        r16 = out["b16"]["sps"] / cleanrl
        print(f"    (b16) / (c) = {r16:.2f}   target >= 2  {'ok' if r16 >= 2 else 'MISSED'}")
        out["b16_over_cleanrl"] = r16
    ms = out["grad_step_ms"]
    print("nature gradient step, batch 32, " + f"{opts.torch_threads} thread(s): "
          + ", ".join(f"{k} {v:.1f} ms" for k, v in ms.items()))
    out["a_over_b"] = a["sps"] / b["sps"]
    out["b_over_cleanrl"] = rb_
    print(f"replay memory: {bpt['measured_bytes_per_transition']:,.0f} bytes per stored transition, measured "
          f"(RSS growth {bpt['rss_growth_bytes'] / 2**20:.1f} MiB for {bpt['transitions']:,} transitions, "
          f"{bpt['episodes']} episodes); allocated {bpt['allocated_bytes_per_transition']:,.0f}; "
          f"CleanRL's buffer {bpt['cleanrl_bytes_per_transition']:,}")
    print(f"load average at the end: {load_average()}")
    print()
    print(results_table(out))
    if opts.json:
        with open(opts.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
