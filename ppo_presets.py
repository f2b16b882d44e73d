"""Published PPO configurations, as `--agents` entries of ppo_mujoco_modsel.py.

`--agents zoo:HalfCheetah cleanrl` puts rl-zoo3's tuned HalfCheetah config and CleanRL's default
up as candidates; a preset may be followed by overrides (`zoo:Hopper,learning_rate=3e-4`).

Source of the zoo's values: DLR-RM/rl-baselines3-zoo, hyperparams/ppo.yml at commit 208b6fd
(Optuna-tuned for 1M steps of one env, except Humanoid's, tuned for 10M). Each is written here
in this script's keys: SB3's `n_steps` is `num_steps`, its `batch_size` (samples per minibatch)
is `num_steps // num_minibatches`, `n_epochs` is `update_epochs`, `clip_range` is `clip_coef`,
`vf_coef` is twice SB3's (its value loss is the mean squared error, this script's half of it),
and `policy_kwargs` are `activation`, `hidden_size`, `ortho_init` and `log_std_init`. SB3 clips
no value loss by default (`clip_vloss=False`) and keeps its step size constant. Every preset
gives every per-agent key, so that it is the published config whatever this script's defaults.

The zoo's Walker2d and Ant configs are left out on purpose: those envs are held out of every
tuning and selection decision here. docs/agents.md says where this PPO still differs from SB3's.
"""

from __future__ import annotations

# SB3's PPO defaults (stable_baselines3.PPO and MlpPolicy) that a zoo entry falls back on, as
# the zoo's entries leave them out.
_SB3_DEFAULTS = {
    "learning_rate": 3e-4, "anneal_lr": False, "num_steps": 2048, "num_minibatches": 32, "update_epochs": 10,
    "gamma": 0.99, "gae_lambda": 0.95, "clip_coef": 0.2, "clip_vloss": False, "norm_adv": True, "ent_coef": 0.0,
    "max_grad_norm": 0.5, "target_kl": None, "desired_kl": None, "hidden_size": 64, "activation": "tanh",
    "ortho_init": True, "log_std_init": 0.0,
}

# policy_kwargs of the zoo's tuned MuJoCo entries: dict(log_std_init=-2, ortho_init=False,
# activation_fn=nn.ReLU, net_arch=dict(pi=[256, 256], vf=[256, 256]))
_ZOO_NETWORK = {"hidden_size": 256, "activation": "relu", "ortho_init": False, "log_std_init": -2.0}


def _zoo(n_steps: int, batch_size: int, vf_coef: float = 0.5, **values) -> dict:
    # SB3 cuts a rollout into minibatches of batch_size; one larger than the rollout is the rollout
    minibatches = max(1, n_steps // batch_size)
    # SB3's value loss is the mean squared error, CleanRL's half of it: the same weight is twice the coefficient
    return {**_SB3_DEFAULTS, "num_steps": n_steps, "num_minibatches": minibatches, "vf_coef": 2 * vf_coef, **values}


PRESETS: dict[str, dict] = {
    # CleanRL's ppo_continuous_action.py as published (it anneals its step size)
    "cleanrl": {"learning_rate": 3e-4, "anneal_lr": True, "num_steps": 2048, "num_minibatches": 32,
                "update_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "clip_coef": 0.2, "clip_vloss": True,
                "norm_adv": True, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "target_kl": None,
                "desired_kl": None, "hidden_size": 64, "activation": "tanh", "ortho_init": True, "log_std_init": 0.0},
    # zoo key HalfCheetah-v4
    "zoo:HalfCheetah": _zoo(512, 64, gamma=0.98, learning_rate=2.0633e-05, ent_coef=0.000401762, clip_coef=0.1,
                            update_epochs=20, gae_lambda=0.92, max_grad_norm=0.8, vf_coef=0.58096, **_ZOO_NETWORK),
    # zoo key Hopper-v4
    "zoo:Hopper": _zoo(512, 32, gamma=0.999, learning_rate=9.80828e-05, ent_coef=0.00229519, clip_coef=0.2,
                       update_epochs=5, gae_lambda=0.99, max_grad_norm=0.7, vf_coef=0.835671, **_ZOO_NETWORK),
    # zoo key Humanoid-v4 (tuned for 10M steps)
    "zoo:Humanoid": _zoo(512, 256, gamma=0.95, learning_rate=3.56987e-05, ent_coef=0.00238306, clip_coef=0.3,
                         update_epochs=5, gae_lambda=0.9, max_grad_norm=2.0, vf_coef=0.431892, **_ZOO_NETWORK),
    # zoo key Swimmer-v4: 4 envs of 1024 steps there, one rollout of 4096 steps here
    "zoo:Swimmer": _zoo(4096, 256, gamma=0.9999, learning_rate=6e-4, gae_lambda=0.98),
    # zoo key InvertedDoublePendulum-v2 (the same task as -v4)
    "zoo:InvertedDoublePendulum": _zoo(128, 512, gamma=0.98, learning_rate=0.000155454, ent_coef=1.05057e-06,
                                       clip_coef=0.4, update_epochs=10, gae_lambda=0.8, max_grad_norm=0.5,
                                       vf_coef=0.695929),
    # zoo key Reacher-v2 (the same task as -v4)
    "zoo:Reacher": _zoo(512, 32, gamma=0.9, learning_rate=0.000104019, ent_coef=7.52585e-08, clip_coef=0.3,
                        update_epochs=5, gae_lambda=1.0, max_grad_norm=0.9, vf_coef=0.950368),
}


def preset_name(text: str) -> str | None:
    """The preset `text` names (`zoo:HalfCheetah`, `zoo:HalfCheetah-v4` or `cleanrl`), or None."""
    base = text.strip()
    if base.startswith("zoo:") and "-v" in base:
        base = base[: base.rindex("-v")]
    return base if base in PRESETS else None
