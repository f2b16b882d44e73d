"""Load a saved base agent and play it outside training: scripts/evaluate.py and your own code
use `load_agent` and `evaluate`.

    from evaluation import load_agent
    agent = load_agent("runs/HalfCheetah-v4__ppo_mujoco_modsel__d3rb_budget__1__1797000000")
    returns = agent.play(10, seed=0)        # or: env = agent.make_env(seed=0); agent.act(obs)

`load_agent(RUN_DIR)` reads the recommended agent (`recommended_agent.cleanrl_model`, written by
`--save-model`); `load_agent(RUN_DIR, agent=i)` reads agent i from the file with every agent.

How they play, as CleanRL's evaluations do (`saved_agents.PPOPolicy`, `saved_agents.DQNPolicy`):
- PPO: the actor's mean action, on observations normalised with the statistics saved with the
  agent, frozen (they do not move during evaluation); `stochastic=True` samples the action
  from the policy's Gaussian, as in training.
- DQN: ε-greedy with ε = 0.05 on the same DeepMind preprocessing as training, one whole game
  (all lives) per episode; `stochastic=True` uses the ε the agent had at its last training step.

This module sits above the experiment scripts: it rebuilds an agent with the script that wrote
its model file, and nothing the scripts import imports it. A run's own --eval-episodes goes
without it: the script hands the loop its policy class, and `evaluate` lives in run_logging.
"""

from __future__ import annotations

import glob
import os
import re
import sys

from run_logging import eval_seed, evaluate  # noqa: F401  (a run's --eval-episodes records the same way)

RECOMMENDED_FILE = "recommended_agent.cleanrl_model"


class ModelFileError(Exception):
    """A model file that is missing or cannot be read; the message names it."""


def _numpy_globals() -> list:
    """What a numpy array or scalar needs to unpickle, and nothing that can run other code: the
    model files written before they held tensors only had numpy arrays in them."""
    import numpy as np

    core = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray
    dtypes = [type(np.dtype(t)) for t in (np.float16, np.float32, np.float64, np.int8, np.int16, np.int32, np.int64,
                                          np.uint8, np.uint16, np.uint32, np.uint64, np.bool_)]
    return [core._reconstruct, core.scalar, np.ndarray, np.dtype, *dtypes]


def _read(path: str) -> dict:
    """A model file's contents, loaded with weights_only=True (tensors and plain data; loading runs
    no code). A file from before that, with numpy arrays, loads with numpy's array types allowed
    as well, and a note says how to convert it; a file that needs anything else is refused."""
    import pickle

    import torch

    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: no such model file (it is written by --save-model)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        try:
            with torch.serialization.safe_globals(_numpy_globals()):
                payload = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as e:
            named = re.search(r"GLOBAL (\S+)", str(e))
            needs = named.group(1) if named else "objects other than tensors and plain data"
            raise ModelFileError(f"{path} needs {needs} to load, which could run code: refused, nothing in it was run; "
                                 f"a model file of these scripts holds tensors and plain data only") from None
        except Exception as e:  # noqa: BLE001 - whatever torch.load raises, the file is not one of ours
            raise ModelFileError(f"{path} is damaged or not a saved model ({type(e).__name__})") from None
        print(f"note: {path} was written before model files held tensors only; it loaded, and `python "
              f"scripts/evaluate.py {os.path.dirname(path) or '.'} --convert` rewrites it so", file=sys.stderr)
    except Exception as e:  # noqa: BLE001 - whatever torch.load raises, the file is not one of ours
        raise ModelFileError(f"{path} is damaged or not a saved model ({type(e).__name__})") from None
    if not isinstance(payload, dict) or "args" not in payload:
        raise ModelFileError(f"{path} is not a model file of these scripts (no recorded arguments)")
    return payload


def convert_model_files(run_dir: str) -> list[str]:
    """Rewrite the run's model files with tensors and plain data only (run_logging.plain_data);
    returns the files rewritten. Each is written beside the old one and then moved over it."""
    import torch

    from run_logging import plain_data

    done = []
    for path in sorted(glob.glob(os.path.join(run_dir, "*.cleanrl_model"))):
        payload = plain_data(_read(path))
        torch.save(payload, path + ".tmp")
        os.replace(path + ".tmp", path)
        done.append(path)
    if not done:
        raise ModelFileError(f"{run_dir}: no .cleanrl_model file to convert (they are written by --save-model)")
    return done


def model_path(run_dir: str, agent: int | None = None) -> str:
    """The file `load_agent` reads for `agent` (None: the recommended one) in `run_dir`."""
    if agent is None:
        return os.path.join(run_dir, RECOMMENDED_FILE)
    every = [p for p in glob.glob(os.path.join(run_dir, "*.cleanrl_model")) if not p.endswith(RECOMMENDED_FILE)]
    if not every:
        raise ModelFileError(f"{os.path.join(run_dir, '<exp_name>.cleanrl_model')}: no file with every agent in "
                             f"{run_dir} (it is written by --save-model)")
    return every[0]


def load_agent(path: str, agent: int | None = None):
    """The saved agent in `path` (a run folder or a .cleanrl_model file): a `PPOPolicy` or a
    `DQNPolicy`. Raises ModelFileError naming the file if it is missing or cannot be read."""
    if os.path.isdir(path):
        path = model_path(path, agent)
    payload = _read(path)
    if "agents" in payload:  # the file with every agent
        agents = payload["agents"]
        index = 0 if agent is None else agent
        if not 0 <= index < len(agents):
            raise ModelFileError(f"{path} holds agents 0..{len(agents) - 1}, not agent {index}")
        labels = payload.get("labels") or [f"agent {i}" for i in range(len(agents))]
        payload = {"args": payload["args"], "label": labels[index], "script": payload.get("script"),
                   **agents[index]}
    return policy_from_payload(payload, source=path)


def policy_from_payload(payload: dict, source: str = "memory"):
    """A policy from one agent's saved state (what `--save-model` writes for it)."""
    script = payload.get("script") or ("dqn_atari_modsel" if "architecture" in payload else "ppo_mujoco_modsel")
    # only the script that wrote the file: a PPO user need not have the Atari packages, nor the reverse
    from saved_agents import DQNPolicy, PPOPolicy

    policy_class = DQNPolicy if script.startswith("dqn") else PPOPolicy
    try:
        return policy_class(payload, source)
    except (KeyError, RuntimeError, ValueError) as e:
        raise ModelFileError(f"{source} does not hold a loadable {script} agent ({type(e).__name__}: {e})") from None
