"""Play a saved agent of a finished run on a fresh env, as CleanRL evaluates a saved model.

    python scripts/evaluate.py runs/<run>                      # the recommended agent, 10 episodes
    python scripts/evaluate.py runs/<run> --agent 2 --eval-episodes 20 --capture-video

PPO plays the actor's mean action with the saved observation statistics frozen; DQN plays
ε-greedy with ε = 0.05, a whole game per episode; `--stochastic` plays as in training (sampled
actions; the agent's own ε). Prints mean ± std and keeps every evaluation in the run folder,
under its agent and settings (evals/, and a TensorBoard tag of its own); eval.json is the
recommended agent's. The run needs --save-model. In your own code:
`evaluation.load_agent(run_dir)` (docs/agents.md).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Optional

import tyro


@dataclass
class Args:
    run_dir: tyro.conf.Positional[str]
    """the run folder (it holds recommended_agent.cleanrl_model when the run had --save-model)"""
    agent: Optional[int] = None
    """which agent to play (None: the recommended one)"""
    eval_episodes: int = 10
    """episodes to play"""
    seed: Optional[int] = None
    """the evaluation env's seed (None: one of its own, derived from the run's seed)"""
    stochastic: bool = False
    """play as in training: sampled PPO actions, DQN's training epsilon"""
    capture_video: bool = False
    """record every evaluation episode into RUN_DIR/videos/eval"""
    convert: bool = False
    """rewrite the run's model files with tensors and plain data only (for files from before they were so), then stop"""


def main(argv: list[str] | None = None) -> dict:
    import evaluation
    from command_line import exit_on_error, parse_command_line

    with exit_on_error():  # a command line it cannot read: one line, exit 2
        args = parse_command_line(Args, argv)

    def fail(message: str):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)

    if not os.path.isdir(args.run_dir):
        fail(f"{args.run_dir}: no such run folder")
    if args.convert:
        try:
            done = evaluation.convert_model_files(args.run_dir)
        except evaluation.ModelFileError as e:
            fail(str(e))
        print(f"converted {len(done)} model file(s): {', '.join(done)}; they load with weights_only=True")
        return {"converted": done}
    if args.eval_episodes < 1:
        fail(f"--eval-episodes must be >= 1, got {args.eval_episodes}")
    try:
        policy = evaluation.load_agent(args.run_dir, args.agent)
    except evaluation.ModelFileError as e:
        fail(str(e))
    if args.capture_video:
        try:
            import moviepy  # noqa: F401  (gymnasium's RecordVideo needs it)
        except ImportError:
            fail("--capture-video needs moviepy: pip install moviepy")
    seed = evaluation.eval_seed(policy.args["seed"]) if args.seed is None else args.seed
    recommended = args.agent is None or args.agent == recommended_agent(args.run_dir)
    result = evaluation.evaluate(policy, args.run_dir, args.eval_episodes, seed, stochastic=args.stochastic,
                                 video=args.capture_video, recommended=recommended)
    who = f"agent {result['agent']} ({result['label']})"
    kept = "eval.json and evals/" if recommended and not args.stochastic else "evals/"
    print(f"eval: {result['mean']:.2f} ± {result['std']:.2f} over {result['episodes']} episodes of {who} on "
          f"{result['env_id']}, {result['policy']}, seed {seed}; kept in {kept} of {args.run_dir}")
    return result


def recommended_agent(run_dir: str) -> int | None:
    """The run's recommended agent, from its summary.json (None where that cannot be read)."""
    import json

    try:
        with open(os.path.join(run_dir, "summary.json")) as f:
            return json.load(f).get("recommended_agent")
    except (OSError, ValueError, AttributeError):
        return None


if __name__ == "__main__":
    main()
