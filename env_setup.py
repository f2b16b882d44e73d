"""The env set-up both scripts share: MinAtar's gymnasium ids, which family an env id belongs
to (so that a script given another script's env can name it), and a wrapper found in a stack."""

from __future__ import annotations


MINATAR_GAMES = ("asterix", "breakout", "freeway", "seaquest", "space_invaders")


def register_minatar() -> bool:
    """Register MinAtar's gymnasium ids (MinAtar/<Game>-v0, -v1, as minatar.gym names them) once;
    gymnasium 1.x no longer loads the entry point minatar declares for it. False where minatar is
    not installed. The package itself is imported only when a game is made: it imports seaborn
    and scipy, seconds that an Atari or MuJoCo run would pay for nothing."""
    import importlib.util

    import gymnasium as gym

    if "MinAtar/Breakout-v1" in gym.envs.registry:
        return True
    if importlib.util.find_spec("minatar") is None:
        return False
    for game in MINATAR_GAMES:
        name = game.title().replace("_", "")
        for version, minimal in (("v0", False), ("v1", True)):
            gym.register(id=f"MinAtar/{name}-{version}", entry_point="minatar.gym:BaseEnv",
                         kwargs=dict(game=game, use_minimal_action_set=minimal))
    return True


def env_family(env_id: str) -> str | None:
    """Which kind of env `env_id` is registered as: atari, minatar, mujoco or other (None: no such
    id), so that a script given an env it does not take can name the one that does."""
    import gymnasium as gym

    try:
        import ale_py

        gym.register_envs(ale_py)
    except ImportError:
        pass
    register_minatar()
    spec = gym.envs.registry.get(env_id)
    if spec is None:
        return None
    entry = str(spec.entry_point).lower()
    for family in ("ale_py", "minatar", "mujoco"):
        if family in entry:
            return "atari" if family == "ale_py" else family
    return "other"


def find_wrapper(env, cls: type):
    """The wrapper of type `cls` in `env`'s stack (the agents read their normalisation and
    life-loss wrappers' state through it); LookupError if there is none."""
    import gymnasium as gym

    while isinstance(env, gym.Wrapper):
        if isinstance(env, cls):
            return env
        env = env.env
    raise LookupError(f"{cls.__name__} not found in the wrapper stack")
