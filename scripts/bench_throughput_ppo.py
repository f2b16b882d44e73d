"""Throughput and memory of ppo_mujoco_modsel.py (the PPO part of the throughput benchmark).

Measures, side by side in one run on this machine (HalfCheetah-v4, 40,960 steps by default):
  (a) the script with 5 rates and d3rb,
  (b) the script with one rate (plain PPO),
  (s) with --with-sharing: (a) with --share-rollouts (every rollout also updates the 4 others),
  (z) with --with-presets: each of rl-zoo3's tuned configs alone (`--agents zoo:<Env>`; the
      256-wide networks, longer epochs), and zoo:HalfCheetah with the torch update, beside CleanRL's
      config alone, by wall and CPU time,
  (c) for reference, CleanRL's ppo_continuous_action.py on this machine, as a reference figure given to the script:
      about 1,150-1,190 SPS (its own steady-state SPS print, 40,960 steps, torch 2.13 CPU,
      gymnasium 1.4); Stable-Baselines3 PPO about 1,380-1,510 steps/s on the same work.
Targets: (a) >= 0.95 x (b); (b) >= 1,500 SPS; each extra agent adds < 50 MB of peak memory.

Each measurement runs in its own fresh Python process (so peak RSS belongs to that run alone);
(a) and (b) alternate, `--repeats` times each, and the best of each is compared, so that load
from other processes on a shared machine hurts both alike. SPS is the script's own figure
(environment steps of all agents / wall time of the training loop, as CleanRL prints it);
"CPU SPS" divides by the process's CPU time instead and is insensitive to other load.

    python scripts/bench_throughput_ppo.py                 # the figures of docs/results.md
    python scripts/bench_throughput_ppo.py --steps 8192 --repeats 1   # quick look
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLEANRL_REFERENCE_SPS = (1150, 1190)
SB3_REFERENCE_SPS = (1380, 1510)
TARGET_SPS = 1500
TARGET_RATIO = 0.95
TARGET_MB_PER_AGENT = 50.0


def _child(argv: list[str]) -> None:
    """Run ppo_mujoco_modsel.main(argv) in this process and print one JSON line of figures."""
    import ppo_mujoco_modsel
    import run_logging

    cpu_start = []

    class TimedRoundLogger(run_logging.RoundLogger):
        # the script's SPS clock starts when its RoundLogger is made; start the CPU clock there too
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            cpu_start.append(time.process_time())

    run_logging.RoundLogger = TimedRoundLogger  # selection_loop.run_experiment imports it from there
    update_cpu = [0.0]
    original_update = ppo_mujoco_modsel.PPOBaseAgent.update

    def timed_update(self, *a, **kw):
        t0 = time.process_time()
        original_update(self, *a, **kw)
        update_cpu[0] += time.process_time() - t0

    ppo_mujoco_modsel.PPOBaseAgent.update = timed_update
    summary = ppo_mujoco_modsel.main(argv)
    cpu = time.process_time() - cpu_start[0]
    maxrss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print("BENCH_RESULT " + json.dumps({
        "sps": summary["sps"],
        "wall_s": summary["wall_time_s"],
        "steps": summary["global_step"],
        "cpu_s": cpu,
        "maxrss_mb": maxrss_kb / 1024.0,
        "rounds": summary["rounds"],
        "updates": int(sum(summary["agent_updates"]) + sum(summary.get("agent_shared_updates", []))),
        "update_cpu_s": update_cpu[0],
    }), flush=True)


def run_config(flags: list[str], steps: int, env_id: str, runs_dir: str) -> dict:
    argv = ["--env-id", env_id, "--total-timesteps", str(steps), "--no-progress", "--no-cuda",
            "--runs-dir", runs_dir, *flags]
    cmd = [sys.executable, os.path.abspath(__file__), "--_child", *argv]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    for line in proc.stdout.splitlines():
        if line.startswith("BENCH_RESULT "):
            return json.loads(line[len("BENCH_RESULT "):])
    raise RuntimeError(f"benchmark run failed ({' '.join(flags)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--_child":
        _child(argv[1:])
        return {}
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=40960, help="environment steps per run (default 40960)")
    ap.add_argument("--env-id", default="HalfCheetah-v4")
    ap.add_argument("--repeats", type=int, default=2, help="runs of (a) and of (b) each, alternating (default 2)")
    ap.add_argument("--with-torch-update", action="store_true",
                    help="also time (b) with --no-numpy-update (torch autograd PPO update), for information")
    ap.add_argument("--with-sharing", action="store_true",
                    help="also time (a) with --share-rollouts, the cost of every agent learning from every rollout")
    ap.add_argument("--with-shared-policy", action="store_true",
                    help="also time the default candidates with and without --shared-policy beside CleanRL's config alone")
    ap.add_argument("--with-presets", action="store_true",
                    help="also time each rl-zoo3 preset alone (and zoo:HalfCheetah with the torch update) beside "
                         "CleanRL's config alone")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)

    # (a) and (b): the paper's independent agents, one policy each, as these figures have always been
    configs = {
        "a": ("(a) 5 rates, d3rb", ["--no-shared-policy", "--learning-rates", "1e-2", "1e-3", "1e-4", "1e-5", "1e-6",
                                    "--selector", "d3rb"]),
        "b": ("(b) 1 rate (plain PPO)", ["--no-shared-policy", "--learning-rates", "3e-4"]),
    }
    if args.with_torch_update:
        configs["b_torch"] = ("(b') 1 rate, torch autograd update", [*configs["b"][1], "--no-numpy-update"])
    if args.with_sharing:
        configs["s"] = ("(s) 5 rates, d3rb, --share-rollouts", [*configs["a"][1], "--share-rollouts"])
    if args.with_presets or args.with_shared_policy:
        configs["c1"] = ("(c1) CleanRL's default config alone", ["--no-shared-policy", "--agents",
                                                                "learning_rate=0.0003,anneal_lr=True"])
    if args.with_presets:
        sys.path.insert(0, ROOT)
        import ppo_presets

        for name in ppo_presets.PRESETS:
            if name.startswith("zoo:"):
                configs[name] = (f"(z) {name} alone", ["--no-shared-policy", "--agents", name])
        configs["zoo:HalfCheetah torch"] = ("(z') zoo:HalfCheetah, torch update",
                                            ["--no-shared-policy", "--agents", "zoo:HalfCheetah", "--no-numpy-update"])
    if args.with_shared_policy:
        configs["p"] = ("(p) the default candidates, --shared-policy", ["--shared-policy"])
        configs["d"] = ("(d) the default candidates, independent", ["--no-shared-policy"])

    print(f"PPO throughput, {args.env_id}, {args.steps:,} steps per run, {args.repeats} run(s) each, "
          f"{os.cpu_count()} CPU(s); load average at start {os.getloadavg()[0]:.2f}", flush=True)
    results: dict[str, list[dict]] = {k: [] for k in configs}
    with tempfile.TemporaryDirectory(prefix="bench_ppo_") as runs_dir:
        for rep in range(args.repeats):
            for key in (("b", "a") if rep % 2 == 0 else ("a", "b")) + tuple(k for k in configs if k not in ("a", "b")):
                label, flags = configs[key]
                r = run_config(flags, args.steps, args.env_id, runs_dir)
                results[key].append(r)
                print(f"  {label:38s} {r['sps']:7.0f} SPS  (CPU SPS {r['steps'] / r['cpu_s']:6.0f}, "
                      f"peak RSS {r['maxrss_mb']:6.1f} MB, {r['updates']} PPO updates)", flush=True)

    def best(key: str) -> dict:
        return max(results[key], key=lambda r: r["sps"])

    a, b = best("a"), best("b")
    ratio = a["sps"] / b["sps"]
    cpu_ratio = (a["steps"] / a["cpu_s"]) / (b["steps"] / b["cpu_s"])

    def per_step_us(r: dict) -> float:  # CPU per env step outside the PPO updates: acting, env, mechanism
        return 1e6 * (r["cpu_s"] - r["update_cpu_s"]) / r["steps"]

    def per_update_ms(r: dict) -> float:
        return 1e3 * r["update_cpu_s"] / max(r["updates"], 1)

    mb_per_agent = (min(r["maxrss_mb"] for r in results["a"]) - min(r["maxrss_mb"] for r in results["b"])) / 4.0
    out = {
        "env_id": args.env_id,
        "steps": args.steps,
        "a_sps": a["sps"],
        "b_sps": b["sps"],
        "ratio_a_over_b": ratio,
        "cpu_ratio_a_over_b": cpu_ratio,
        "a_cpu_us_per_step_outside_updates": per_step_us(a),
        "b_cpu_us_per_step_outside_updates": per_step_us(b),
        "a_cpu_ms_per_update": per_update_ms(a),
        "b_cpu_ms_per_update": per_update_ms(b),
        "a_cpu_sps": a["steps"] / a["cpu_s"],
        "b_cpu_sps": b["steps"] / b["cpu_s"],
        "a_peak_rss_mb": a["maxrss_mb"],
        "b_peak_rss_mb": b["maxrss_mb"],
        "mb_per_extra_agent": mb_per_agent,
        "cleanrl_reference_sps": list(CLEANRL_REFERENCE_SPS),
        "sb3_reference_sps": list(SB3_REFERENCE_SPS),
        "load_average_end": os.getloadavg()[0],
        "runs": results,
    }
    if "b_torch" in results:
        out["b_torch_sps"] = best("b_torch")["sps"]
    if "s" in results:
        sh = best("s")
        out.update(s_sps=sh["sps"], s_cpu_sps=sh["steps"] / sh["cpu_s"], s_updates=sh["updates"],
                   s_cpu_ms_per_update=per_update_ms(sh))

    if "p" in results:
        p_, d_, c1 = best("p"), best("d"), best("c1")
        out.update(p_sps=p_["sps"], d_sps=d_["sps"], c1_sps=c1["sps"], p_cpu_sps=p_["steps"] / p_["cpu_s"],
                   c1_cpu_sps=c1["steps"] / c1["cpu_s"], p_wall_over_c1=c1["sps"] / p_["sps"],
                   p_cpu_over_c1=(c1["steps"] / c1["cpu_s"]) / (p_["steps"] / p_["cpu_s"]),
                   d_wall_over_c1=c1["sps"] / d_["sps"])

    presets = [k for k in results if k.startswith("zoo:")]
    if presets:
        c1 = best("c1")
        out["presets"] = {k: {"sps": best(k)["sps"], "cpu_sps": best(k)["steps"] / best(k)["cpu_s"],
                              "wall_over_c1": c1["sps"] / best(k)["sps"],
                              "cpu_over_c1": (c1["steps"] / c1["cpu_s"]) / (best(k)["steps"] / best(k)["cpu_s"]),
                              "cpu_ms_per_update": per_update_ms(best(k)), "updates": best(k)["updates"]}
                          for k in presets}

    ok = lambda cond: "ok" if cond else "MISSED"  # noqa: E731
    print()
    print(f"PPO, {args.env_id}, {args.steps:,} steps (best of {args.repeats}):")
    print(f"  (a) ppo_mujoco_modsel.py, 5 rates, d3rb : {a['sps']:7.0f} SPS  (CPU SPS {out['a_cpu_sps']:.0f})")
    print(f"  (b) ppo_mujoco_modsel.py, 1 rate        : {b['sps']:7.0f} SPS  (CPU SPS {out['b_cpu_sps']:.0f})")
    if "b_torch_sps" in out:
        print(f"  (b') same, --no-numpy-update (torch)    : {out['b_torch_sps']:7.0f} SPS")
    if "s_sps" in out:
        print(f"  (s) (a) with --share-rollouts          : {out['s_sps']:7.0f} SPS  (CPU SPS {out['s_cpu_sps']:.0f}); "
              f"(s)/(a) = {out['s_sps'] / a['sps']:.2f}, by CPU time {out['s_cpu_sps'] / out['a_cpu_sps']:.2f}; "
              f"{out['s_updates']} updates (own and shared) against {a['updates']}")
    if "p_sps" in out:
        print(f"  (p) --shared-policy, default candidates : {out['p_sps']:7.0f} SPS; (d) independent: "
              f"{out['d_sps']:7.0f} SPS; (c1) CleanRL's config alone: {out['c1_sps']:7.0f} SPS")
        print(f"  wall time over (c1)'s: (p) {out['p_wall_over_c1']:.2f}x (target <= 1.5: "
              f"{ok(out['p_wall_over_c1'] <= 1.5)}), by CPU time {out['p_cpu_over_c1']:.2f}x; (d) {out['d_wall_over_c1']:.2f}x")
    for k, p in out.get("presets", {}).items():
        print(f"  {k:38s}: {p['sps']:7.0f} SPS, {p['wall_over_c1']:.2f}x (c1)'s wall time, {p['cpu_over_c1']:.2f}x "
              f"its CPU time; {p['updates']} updates, {p['cpu_ms_per_update']:.0f} ms of CPU each")
    print(f"  (c) CleanRL ppo_continuous_action.py    : about {CLEANRL_REFERENCE_SPS[0]:,}-{CLEANRL_REFERENCE_SPS[1]:,} SPS "
          f"(reference figure for this machine); SB3 PPO about "
          f"{SB3_REFERENCE_SPS[0]:,}-{SB3_REFERENCE_SPS[1]:,}")
    print(f"  (a)/(b) = {ratio:.3f}  (target >= {TARGET_RATIO}: {ok(ratio >= TARGET_RATIO)}); note that (a) ran "
          f"{a['updates']} PPO updates and (b) {b['updates']}: each agent updates only when its own "
          f"2048-step buffer is full")
    print(f"  (a)/(b) by CPU time = {cpu_ratio:.3f}; CPU per env step outside the updates: (a) {per_step_us(a):.0f} us, "
          f"(b) {per_step_us(b):.0f} us; CPU per PPO update: (a) {per_update_ms(a):.0f} ms, (b) {per_update_ms(b):.0f} ms")
    print(f"  (b) = {b['sps']:.0f} SPS  (target >= {TARGET_SPS}: {ok(b['sps'] >= TARGET_SPS)})")
    print(f"  peak RSS {b['maxrss_mb']:.0f} MB with 1 agent, {a['maxrss_mb']:.0f} MB with 5: "
          f"{mb_per_agent:.1f} MB per extra agent  (target < {TARGET_MB_PER_AGENT:.0f}: "
          f"{ok(mb_per_agent < TARGET_MB_PER_AGENT)})")
    print(f"  load average at the end {out['load_average_end']:.2f} on {os.cpu_count()} CPU(s) "
          f"(other processes lower wall-clock SPS; CPU SPS is unaffected)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
