"""What both experiment scripts log: the run folder, TensorBoard tags, progress lines,
rounds.csv, summary.json and eval.json.

Kept in one place so that `ppo_mujoco_modsel.py` and `dqn_atari_modsel.py` write the same tags
and files, which the sweep, benchmark and plotting scripts read.
"""

from __future__ import annotations

import json
import os
import secrets
import sys
import time
from collections import deque

import numpy as np

from model_selectors import Selector, recommendation_certainty


def open_run(args, horizon: int, resume_step: int | None = None, agent_labels: list[str] | None = None):
    """Create runs_dir/<run_name> with its TensorBoard writer and hyperparameter table.

    run_name is --run-name, else CleanRL's with the selector in it. A resumed run
    (`resume_step`, the checkpoint's global step) reopens args.resume, and its writer purges
    what the stopped run logged after that step, so that no point is there twice.
    With --track, a Weights & Biases run is started first (its TensorBoard sync must patch the
    writer), and a resumed run continues the same W&B run (`start_tracking`).
    Returns (run_dir, writer, args_dict), args_dict being what summary.json records as the
    arguments.
    """
    from dataclasses import asdict

    from torch.utils.tensorboard import SummaryWriter

    args_dict = asdict(args)
    args_dict["selector_horizon_used"] = horizon
    args_dict["resume"] = None  # how this start was launched: a resumed run records what a whole one would
    if resume_step is not None:
        start_tracking(args, args_dict, args.resume, agent_labels)
        # Everything up to and including the checkpoint's last round was logged at steps <= resume_step.
        _wait_past_event_files(args.resume)
        return args.resume, SummaryWriter(args.resume, purge_step=resume_step + 1), args_dict
    # an id's namespace (MinAtar/Breakout-v1) would make a folder of its own
    env_name = args.env_id.replace("/", "-")
    run_name = args.run_name or f"{env_name}__{args.exp_name}__{args.selector}__{args.seed}__{int(time.time())}"
    run_dir = os.path.join(args.runs_dir, run_name)
    os.makedirs(run_dir, exist_ok=True)
    start_tracking(args, args_dict, run_dir, agent_labels)
    writer = SummaryWriter(run_dir)
    write_hparams(writer, args_dict)
    return run_dir, writer, args_dict


def _wait_past_event_files(run_dir: str) -> None:
    """Until the second after the newest event file's. TensorBoard reads a folder's event files
    in name order, and a name starts with the second its writer opened: a resumed run's file
    must sort after the stopped run's (a stopped run resumed within the second it started in
    would otherwise have its first part read last, after the purge meant for it)."""
    stamps = []
    for name in os.listdir(run_dir):
        parts = name.split(".")
        if name.startswith("events.out.tfevents.") and len(parts) > 3 and parts[3].isdigit():
            stamps.append(int(parts[3]))
    while stamps and time.time() < max(stamps) + 1:
        time.sleep(0.05)


WANDB_ID_FILE = "wandb_run_id"


def start_tracking(args, args_dict: dict, run_dir: str, agent_labels: list[str] | None) -> None:
    """--track: a W&B run named after the run folder, with the arguments and agent labels as its
    config and every TensorBoard scalar synced. Its id is kept in the run folder, so that
    --resume continues the same W&B run. Its files go where CleanRL's go, ./wandb: inside the
    TensorBoard folder, the copies of the event files that W&B keeps would be synced again."""
    if not getattr(args, "track", False):
        return
    import wandb

    id_path = os.path.join(run_dir, WANDB_ID_FILE)
    if os.path.exists(id_path):
        with open(id_path) as f:
            run_id = f.read().strip()
    else:
        run_id = secrets.token_hex(4)  # W&B ids are lower-case letters and digits
        with open(id_path, "w") as f:
            f.write(run_id + "\n")
    wandb.init(project=args.wandb_project_name, entity=args.wandb_entity, sync_tensorboard=True,
               config={**args_dict, "agent_labels": list(agent_labels or [])}, name=os.path.basename(run_dir),
               id=run_id, resume="allow", save_code=True)


def finish_tracking(args, summary: dict | None, exit_code: int = 0) -> None:
    """With --track: the summary's figures as the W&B run's summary, then close the W&B run."""
    if not args.track:
        return
    import wandb

    if wandb.run is None:
        return
    if summary is not None:
        # under run/: W&B's TensorBoard sync keeps its own global_step (and _step) in the summary
        figures = {f"run/{key}": summary[key] for key in ("recommended_agent", "recommended_label", "global_step",
                                                          "selector_mean_return_last10", "rounds", "sps", "wall_time_s")}
        figures["run/retired"] = len(summary["retired"])
        figures["run/separated"] = summary["certainty"]["separated"]
        for agent in summary["agents"]:
            figures[f"run/fraction/{agent['index']}"] = agent["fraction"]
        if "eval" in summary:
            figures["eval/mean_return"], figures["eval/std_return"] = summary["eval"]["mean"], summary["eval"]["std"]
        wandb.run.summary.update(figures)
    wandb.finish(exit_code=exit_code)


def write_hparams(writer, args: dict) -> None:
    """The hyperparameter table CleanRL writes, as TensorBoard text."""
    rows = "\n".join(f"|{key}|{value}|" for key, value in args.items())
    writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{rows}")


def plain_data(value):
    """`value` as tensors and plain data only (numpy arrays become tensors, numpy scalars Python
    numbers), so that the file it is saved in loads with torch.load(weights_only=True): loading
    it runs no code."""
    import torch

    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.array(value))  # a copy: the file must not share the live arrays
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: plain_data(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain_data(item) for item in value)
    return value


def save_agents(run_dir: str, args_dict: dict, agents: list, selector: Selector, labels: list[str],
                exp_name: str, script: str | None = None) -> None:
    """--save-model: every agent and the selector in one file (CleanRL's name), and the agent the
    selector recommends alone in recommended_agent.cleanrl_model. Each agent has `state_dict()`.
    `evaluation.load_agent` reads both back."""
    import torch

    model_path = os.path.join(run_dir, f"{exp_name}.cleanrl_model")
    torch.save(plain_data({"args": args_dict, "script": script, "labels": list(labels),
                           "agents": [a.state_dict() for a in agents], "selector": selector.state_dict()}), model_path)
    best = selector.recommend()
    if best < 0:  # every agent failed: there is nothing to recommend
        print(f"model saved to {model_path}; every agent failed, so no recommended agent was saved")
        return
    best_path = os.path.join(run_dir, "recommended_agent.cleanrl_model")
    torch.save(plain_data({"args": args_dict, "script": script, "label": labels[best], **agents[best].state_dict()}),
               best_path)
    print(f"model saved to {model_path}; the recommended agent, {best} ({labels[best]}), alone in {best_path}")


def eval_seed(run_seed: int) -> int:
    """A seed of its own for evaluation, from the run's seed: no agent's env uses it (agents
    draw theirs from (seed, index) with small indices)."""
    return int(np.random.SeedSequence(entropy=run_seed, spawn_key=(10_000,)).generate_state(1)[0])


def evaluate(policy, run_dir: str, episodes: int, seed: int, stochastic: bool = False,
             video: bool = False, writer=None, recommended: bool = True) -> dict:
    """Play `episodes` episodes of a saved agent's `policy` (a script's PPOPolicy or DQNPolicy)
    and keep the result; returns it. --eval-episodes and scripts/evaluate.py both record through it.

    Every evaluation is kept under its agent and settings, in evals/eval_agent<i>_<mean|sampled>_
    seed<s>_<n>ep.json and the TensorBoard tag eval/agent_<i>_<mean|sampled>_seed<s>/episodic_return,
    so that none overwrites or mixes with another. eval.json is the recommended agent's
    (`recommended`) evaluation of its mean action, and the run's own --eval-episodes (`writer`,
    the run's) also logs eval/episodic_return."""
    video_folder = os.path.join(run_dir, "videos", "eval") if video else None
    returns = policy.play(episodes, seed, stochastic=stochastic, video_folder=video_folder)
    agent = policy.index
    settings = f"agent{agent}_{'sampled' if stochastic else 'mean'}_seed{seed}"
    own_writer = writer is None
    if own_writer:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(run_dir)
    for k, r in enumerate(returns):
        writer.add_scalar(f"eval/{settings}/episodic_return", r, k)
        if not own_writer:
            writer.add_scalar("eval/episodic_return", r, k)
    if own_writer:
        writer.close()
    result = {"agent": agent, "label": policy.label, "env_id": policy.env_id, "episodes": len(returns),
              "seed": seed, "policy": policy.describe(), "stochastic": stochastic, "returns": returns,
              "mean": float(np.mean(returns)), "std": float(np.std(returns)), "model": policy.source,
              "videos": video_folder}
    os.makedirs(os.path.join(run_dir, "evals"), exist_ok=True)
    _write_json(os.path.join(run_dir, "evals", f"eval_{settings}_{len(returns)}ep.json"), result)
    if recommended and not stochastic:
        _write_json(os.path.join(run_dir, "eval.json"), result)
    return result


def _write_json(path: str, value) -> None:
    """`value` as JSON at `path`, whole or not at all (written beside it, then renamed)."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(value, f, indent=2, default=str)
    os.replace(tmp, path)


ROUNDS_HEADER = "round,global_step,agent,episodic_return,episodic_length,normalized_return\n"


class DamagedLog(Exception):
    """A run's rounds.csv that does not hold the rounds its checkpoint describes."""


def check_rounds_log(run_dir: str, rounds: int) -> None:
    """Raise DamagedLog unless run_dir/rounds.csv starts with its header and `rounds` whole,
    numbered lines (what a checkpoint taken after round `rounds` describes); lines after those
    are the rounds a resumed run plays again."""
    path = os.path.join(run_dir, "rounds.csv")
    try:
        with open(path, newline="") as f:
            header = f.readline()
            lines = [line for _, line in zip(range(rounds), f)]
    except OSError as e:
        raise DamagedLog(f"{path} cannot be read ({e.strerror or e})") from None
    if header != ROUNDS_HEADER:
        raise DamagedLog(f"{path} does not start with its header line")
    whole = 0
    for line in lines:
        fields = line.split(",")
        if not line.endswith("\n") or len(fields) != 6 or fields[0] != str(whole + 1):
            break
        whole += 1
    if whole < rounds:
        raise DamagedLog(f"{path} holds {whole} whole rounds where the checkpoint has {rounds}")


def _keep_first_lines(path: str, count: int) -> None:
    """Cut a text file to its first `count` lines, atomically."""
    with open(path) as f:
        lines = [line for _, line in zip(range(count), f)]
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.writelines(lines)
    os.replace(tmp, path)


# Where a reader of summary.json finds how often the verdict was right on the selection benchmark.
CERTAINTY_ON_THE_BENCHMARK = ("docs/results.md, section 1, 'How sure the run says it is': over the benchmark cells, how "
                              "often 'separated' recommended the best solo agent, and how often the best solo agent "
                              "was the recommendation or a contender")


class RoundLogger:
    """Writes the per-round tags, throttled SPS and progress, and the final summary.json."""

    @classmethod
    def for_run(cls, writer, selector: Selector, args, agent_labels: list[str],
                resumed: dict | None = None) -> "RoundLogger":
        """The logger for a script's run, from its --selector, --total-timesteps and --progress;
        `resumed` is the `state_dict()` of the logger of the run being resumed."""
        return cls(writer, selector, selector_name=args.selector, agent_labels=agent_labels,
                   total_timesteps=args.total_timesteps, progress=args.progress, resumed=resumed)

    def __init__(
        self,
        writer,
        selector: Selector,
        *,
        selector_name: str,
        agent_labels: list[str],
        total_timesteps: int,
        progress: bool = True,
        print_every_s: float = 5.0,
        resumed: dict | None = None,
    ):
        self.writer = writer
        self.selector = selector
        self.selector_name = selector_name
        self.agent_labels = list(agent_labels)
        self.num_agents = len(self.agent_labels)
        self.total_timesteps = total_timesteps
        self.progress = progress
        self.print_every_s = print_every_s
        self.start_time = time.time()
        self._last_tick = self.start_time
        self._last_print = self.start_time
        self.rounds = 0
        self.agent_rounds = np.zeros(self.num_agents, dtype=np.int64)
        self.agent_returns = [deque(maxlen=10) for _ in range(self.num_agents)]
        self.recent_returns = deque(maxlen=10)
        self.last_round = None
        self.checkpoint_seconds = 0.0
        self.retired: list[dict] = []  # {agent, label, step, reason} of each failed agent
        self.log_dir = getattr(writer, "log_dir", None)
        self.learned_steps = None  # agents -> the transitions in each one's updates, where the script counts them
        self.progress_note = None  # () -> a few words the progress line adds (--selector holdout's last choice)
        self.verdict_note = None  # () -> what the verdict adds (how often --selector holdout told the rules apart)
        if resumed is not None:
            self._load_state_dict(resumed)
        else:
            rows = "\n".join(f"|{i}|{label}|" for i, label in enumerate(self.agent_labels))
            writer.add_text("agents", f"|agent|label|\n|-|-|\n{rows}")
        # One line per round, so that a run's whole sequence of choices and returns can be read
        # back exactly (TensorBoard's readers subsample long scalar series).
        self.rounds_file = None
        if self.log_dir is not None:
            os.makedirs(self.log_dir, exist_ok=True)
            path = os.path.join(self.log_dir, "rounds.csv")
            if resumed is not None:
                _keep_first_lines(path, 1 + self.rounds)  # the rounds after the checkpoint are played again
                self.rounds_file = open(path, "a", buffering=1)
            else:
                self.rounds_file = open(path, "w", buffering=1)
                self.rounds_file.write(ROUNDS_HEADER)

    def state_dict(self) -> dict:
        """The counters a resumed run goes on from, and the wall time spent so far."""
        return {"rounds": self.rounds, "agent_rounds": self.agent_rounds.copy(),
                "agent_returns": [list(d) for d in self.agent_returns], "recent_returns": list(self.recent_returns),
                "last_round": self.last_round, "elapsed_s": time.time() - self.start_time,
                "checkpoint_seconds": self.checkpoint_seconds, "retired": [dict(r) for r in self.retired]}

    def _load_state_dict(self, state: dict) -> None:
        self.rounds = int(state["rounds"])
        self.agent_rounds = np.array(state["agent_rounds"], dtype=np.int64)
        for d, values in zip(self.agent_returns, state["agent_returns"]):
            d.extend(values)
        self.recent_returns.extend(state["recent_returns"])
        self.last_round = state["last_round"]
        self.start_time = time.time() - float(state["elapsed_s"])
        self.checkpoint_seconds = float(state["checkpoint_seconds"])
        self.retired = [dict(r) for r in state.get("retired", [])]

    def note(self, message: str, seconds: float = 0.0) -> None:
        """One dated line in the run folder's checkpoints.log (and on stdout with --progress);
        `seconds` spent writing a checkpoint are added to the run's total."""
        self.checkpoint_seconds += seconds
        if self.log_dir is not None:
            with open(os.path.join(self.log_dir, "checkpoints.log"), "a") as f:
                f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {message}\n")
        if self.progress:
            print(message, flush=True)

    def warn(self, message: str) -> None:
        """One warning line on stderr (whatever --progress says), also kept in checkpoints.log."""
        print(f"warning: {message}", file=sys.stderr, flush=True)
        if self.log_dir is not None:
            with open(os.path.join(self.log_dir, "checkpoints.log"), "a") as f:
                f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} warning: {message}\n")

    def log_retired(self, global_step: int, agent: int, reason: str) -> None:
        """Agent `agent` failed and is retired: one warning line, a TensorBoard text entry and
        `selector/retired/<agent>`, and an entry in summary.json's `retired`."""
        label = self.agent_labels[agent]
        self.retired.append({"agent": agent, "label": label, "step": int(global_step), "reason": reason})
        self.warn(f"agent {agent} ({label}) failed at step {global_step:,} and is retired: {reason}; "
                  f"the run goes on with the others")
        self.writer.add_text("selector/retired", f"agent {agent} ({label}) at step {global_step}: {reason}",
                             global_step)
        self.writer.add_scalar(f"selector/retired/{agent}", 1.0, global_step)

    def sync(self) -> None:
        """Everything logged so far onto the disk (TensorBoard's events, rounds.csv), before a
        checkpoint that describes it is written: a run killed after the checkpoint resumes
        with the log its checkpoint describes."""
        self.writer.flush()
        if self.rounds_file is not None:
            self.rounds_file.flush()
            os.fsync(self.rounds_file.fileno())

    def close_rounds(self) -> None:
        if self.rounds_file is not None:
            self.rounds_file.close()

    def log_round(self, global_step: int, agent: int, episodic_return: float, episodic_length: int,
                  normalized_return: float) -> None:
        self.rounds += 1
        self.agent_rounds[agent] += 1
        self.agent_returns[agent].append(float(episodic_return))
        self.recent_returns.append(float(episodic_return))
        self.last_round = (agent, float(episodic_return))
        if self.rounds_file is not None:
            self.rounds_file.write(f"{self.rounds},{global_step},{agent},{float(episodic_return)!r},"
                                   f"{int(episodic_length)},{float(normalized_return)!r}\n")
        add = self.writer.add_scalar
        add("charts/episodic_return", episodic_return, global_step)
        add("charts/episodic_length", episodic_length, global_step)
        add("selector/agent", agent, global_step)
        add("selector/normalized_return", normalized_return, global_step)
        add(f"agents/{agent}/episodic_return", episodic_return, global_step)
        for i, fraction in enumerate(self.agent_rounds / self.rounds):
            add(f"selector/fraction/{i}", fraction, global_step)
        for key, value in self.selector.stats().items():
            if np.ndim(value) == 0:
                add(f"selector/{key}", float(value), global_step)
            else:
                for i, v in enumerate(np.asarray(value, dtype=np.float64)):
                    add(f"selector/{key}/{i}", v, global_step)

    def sps(self, global_step: int) -> int:
        return int(global_step / max(time.time() - self.start_time, 1e-9))

    def tick(self, global_step: int, every_s: float = 2.0) -> None:
        """Cheap enough to call every step: logs charts/SPS and prints progress every few seconds."""
        now = time.time()
        if now - self._last_tick < every_s:
            return
        self._last_tick = now
        sps = self.sps(global_step)
        self.writer.add_scalar("charts/SPS", sps, global_step)
        if self.progress and now - self._last_print >= self.print_every_s:
            self._last_print = now
            print(self.progress_line(global_step, sps), flush=True)

    def progress_line(self, global_step: int, sps: int) -> str:
        done = 100.0 * global_step / max(self.total_timesteps, 1)
        fractions = self.agent_rounds / max(self.rounds, 1)
        gone = {r["agent"] for r in self.retired}
        last = "-" if self.last_round is None else f"agent {self.last_round[0]} {self.last_round[1]:.1f}"
        mean = f"{np.mean(self.recent_returns):.1f}" if self.recent_returns else "-"
        learned, kept = "", self.selector.recommend()
        if self.learned_steps is not None and global_step > 0 and kept >= 0:
            learned = f"kept agent learned from {100 * self.learned_steps()[kept] / global_step:.0f}% | "
        note = self.progress_note() if self.progress_note is not None else ""
        return (f"step {global_step:,}/{self.total_timesteps:,} ({done:.0f}%) | {sps:,} SPS | "
                f"round {self.rounds} | last {last} | mean10 {mean} | {learned}{note}"
                f"fractions {' '.join(f'{label} {f:.2f}' + (' RETIRED' if i in gone else '') for i, (label, f) in enumerate(zip(self.agent_labels, fractions)))}")

    def finish(self, summary: dict, run_dir: str) -> None:
        """Close the writer and, with --progress, say how the run went and where it is."""
        self.writer.close()
        if self.progress:
            wall, steps = summary["wall_time_s"], summary["global_step"]
            retired = "".join(f"; agent {r['agent']} ({r['label']}) retired at step {r['step']:,}"
                              for r in summary.get("retired", []))
            mean10 = summary["selector_mean_return_last10"]
            share = summary.get("kept_agent_learned_share")
            learned = "" if share is None else f" (it learned from {100 * share:.1f}% of the steps)"
            recommended = ("no agent to recommend" if summary["recommended_agent"] is None or not summary["rounds"] else
                           f"recommended agent {summary['recommended_agent']} ({summary['recommended_label']}){learned}")
            print(f"done: {steps} steps in {wall:.1f}s ({steps / max(wall, 1e-9):.0f} SPS); selector mean return "
                  f"(last 10 rounds) {'-' if mean10 is None else f'{mean10:.1f}'}; {recommended}{retired}; "
                  f"run folder {run_dir}; "
                  f"{summary['certainty']['verdict']}")

    def certainty(self, agent_steps: list[int] | None = None) -> dict:
        """How sure the recommendation is (model_selectors.recommendation_certainty), with a
        one-line verdict; also written to TensorBoard (selector/separated and a text entry)."""
        report = recommendation_certainty(self.selector, agent_steps=agent_steps)
        label = lambda i: f"{i} ({self.agent_labels[i]})"  # noqa: E731
        learned = self.learned_steps() if self.learned_steps is not None else None
        played = [i for i in range(self.num_agents) if self.selector.counts[i] > 0]
        untrained = [i for i in played if learned is not None and learned[i] == 0]
        if not played:
            verdict = (f"no recommendation: no round finished within --total-timesteps {self.total_timesteps:,}, so no "
                       f"candidate was compared; give a budget of many rounds (a round is one episode, and under "
                       f"--shared-policy the rollout before it too)")
        elif report["recommended"] is None:
            verdict = "no recommendation: every agent failed"
        elif report["recommended"] in untrained:
            verdict = (f"no informed recommendation: agent(s) {', '.join(label(i) for i in untrained)} had not learned "
                       f"from a single step when the run ended, so the selector compared untrained networks; give a "
                       f"--total-timesteps far past each candidate's learning start (PPO: its first rollout, "
                       f"--num-steps; DQN: --learning-starts)")
        elif self.num_agents == 1:
            verdict = "one candidate: there is no other to separate it from"
        elif report["separated"]:
            verdict = (f"the recommendation is separated from every other agent"
                       f"{' and was still improving at the end' if report['recommended_improving'] else ''}")
        elif not report["contenders"] and set(report["untested"]) == set(report["never_played"]):
            verdict = (f"the recommendation is not separated from agent(s) "
                       f"{', '.join(label(i) for i in report['never_played'])}, which never played: nothing rules "
                       f"them out; a larger budget or fewer candidates would tell them apart")
        elif not report["contenders"]:
            verdict = (f"the recommendation is not separated from untested agent(s) "
                       f"{', '.join(label(i) for i in report['untested'])}: it was ahead of them at equal experience, "
                       f"but they were left with under half its {'steps' if agent_steps is not None else 'plays'}, so "
                       f"a late bloomer among them cannot be ruled out; a larger budget or fewer candidates would tell "
                       f"them apart")
        else:
            still = [label(i) for i in report["contenders_improving"]]
            untested = [label(i) for i in report["untested"]]
            verdict = (f"the recommendation is not separated from agent(s) {', '.join(label(i) for i in report['contenders'])}"
                       f"{' (still improving: ' + ', '.join(still) + ')' if still else ''}"
                       f"{'; untested (left with under half its experience): ' + ', '.join(untested) if untested else ''}"
                       f"; a larger budget or fewer candidates would tell them apart")
        if not played or report["recommended"] in untrained:
            report["separated"] = False  # nothing was told apart
        if self.verdict_note is not None:
            verdict += f"; {self.verdict_note()}"
        report["verdict"] = verdict
        report["untrained"] = untrained
        report["scale"] = "the selector's reward: each episodic return normalised to [0, 1] (--return-normalization)"
        report["how_often_right"] = CERTAINTY_ON_THE_BENCHMARK
        step = int(sum(agent_steps)) if agent_steps is not None else self.rounds  # global_step, as every other tag
        self.writer.add_scalar("selector/separated", float(report["separated"]), step)
        self.writer.add_text("selector/certainty", verdict, step)
        return report

    def recommended_agent(self) -> int:
        return self.selector.recommend()

    def recommended_by(self) -> str:
        return self.selector.recommend_rule()

    def write_summary(self, run_dir: str, args: dict, agent_steps: list[int], extra: dict | None = None,
                      agent_seconds: list[float] | None = None) -> dict:
        """`agent_seconds`: wall time spent inside each agent's episodes (acting and learning),
        which gives each agent's own SPS; with it a slow mechanism shows up as a gap between
        an agent's SPS here and in its solo run."""
        wall = time.time() - self.start_time
        self.close_rounds()
        global_step = int(sum(agent_steps))
        fractions = self.agent_rounds / max(self.rounds, 1)
        recommended = self.recommended_agent()

        def mean_or_none(values) -> float | None:
            return float(np.mean(values)) if len(values) else None

        summary = {
            "args": args,
            "selector": self.selector_name,
            "num_agents": self.num_agents,
            "agent_labels": self.agent_labels,
            "rounds": self.rounds,
            "global_step": global_step,
            "wall_time_s": wall,
            "sps": global_step / max(wall, 1e-9),
            "checkpoint_seconds": self.checkpoint_seconds,
            "selector_mean_return_last10": mean_or_none(self.recent_returns),
            "recommended_agent": recommended if recommended >= 0 else None,
            "recommended_label": self.agent_labels[recommended] if recommended >= 0 else None,
            "recommended_by": self.recommended_by() if recommended >= 0 else "nothing: every agent failed",
            "retired": [dict(r) for r in self.retired],
            "agents": [
                {
                    "index": i,
                    "label": self.agent_labels[i],
                    "rounds": int(self.agent_rounds[i]),
                    "steps": int(agent_steps[i]),
                    "fraction": float(fractions[i]),
                    "mean_return_last10": mean_or_none(self.agent_returns[i]),
                    "retired": bool(self.selector.retired[i]),
                    **({} if agent_seconds is None else {
                        "seconds": float(agent_seconds[i]),
                        "sps": agent_steps[i] / agent_seconds[i] if agent_seconds[i] > 0 else None,
                    }),
                }
                for i in range(self.num_agents)
            ],
        }
        summary["certainty"] = self.certainty(agent_steps)
        summary.update(extra or {})
        os.makedirs(run_dir, exist_ok=True)
        _write_json(os.path.join(run_dir, "summary.json"), summary)
        return summary
