"""The env set-up of both scripts: MinAtar's gymnasium ids and games, which family an env id
belongs to (so that a script given another script's env can name it), a wrapper found in a
stack, and each script's check of its env, made once before any agent. Gymnasium, ALE, MinAtar
and MuJoCo are imported where they are used: each script loads only its own."""

from __future__ import annotations

from command_line import fail, one_line


MINATAR_GAMES = ("asterix", "breakout", "freeway", "seaquest", "space_invaders")

# MinAtar games have no time limit (a good Breakout player never loses): a round must end.
MINATAR_GAME_STEPS = 10_000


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


def register_atari() -> bool:
    """Register ALE's gymnasium ids (ale-py ships the ROMs; gymnasium 1.x needs them registered
    explicitly). False where ale-py is not installed: the env is then refused when it is made."""
    import gymnasium as gym

    try:
        import ale_py
    except ImportError:
        return False
    gym.register_envs(ale_py)
    return True


def env_family(env_id: str) -> str | None:
    """Which kind of env `env_id` is registered as: atari, minatar, mujoco or other (None: no such
    id), so that a script given an env it does not take can name the one that does."""
    import gymnasium as gym

    register_atari()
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


def make_with_video(env_id: str, video_folder: str | None = None, every_episode: bool = False, **make_kwargs):
    """gym.make(env_id, **make_kwargs), recording its episodes into `video_folder` where one is
    given: on gymnasium's schedule (episodes 0, 1, 8, 27, ...), or every one for an evaluation."""
    import gymnasium as gym

    if video_folder is None:
        return gym.make(env_id, **make_kwargs)
    env = gym.make(env_id, render_mode="rgb_array", **make_kwargs)
    return gym.wrappers.RecordVideo(env, video_folder, disable_logger=True,
                                   episode_trigger=(lambda _: True) if every_episode else None)


def make_minatar_env(env_id: str, seed: int):
    """A MinAtar game as MinAtar's DQN sees it (sticky actions 0.1, the minimal action set of the
    -v1 ids), with a time limit of MINATAR_GAME_STEPS and GameStats for its score."""
    import gymnasium as gym

    from atari_wrappers import GameStats, MinAtarFrames

    register_minatar()
    env = gym.make(env_id, disable_env_checker=True, max_episode_steps=MINATAR_GAME_STEPS)
    game = env.unwrapped.game
    game.env.random = game.random  # one generator for the game, as seeding makes it anyway
    env = GameStats(env)
    env = MinAtarFrames(env)
    env.action_space.seed(seed)
    return env


# --------------------------------------------------------------------------------------
# each script's check of its env


def check_mujoco_env(env_id: str):
    """ppo_mujoco_modsel.py's env: make `env_id` once to validate it, and return (its action space,
    its time limit or None); ConfigurationError if PPO here cannot train on it."""
    import gymnasium as gym

    from ppo_fast import _mujoco_quiet

    _mujoco_quiet[0] = True
    try:
        env = gym.make(env_id)
    except ImportError as e:
        if "mujoco<3" in str(e) or "mujoco < 3" in str(e):
            fail(
                f"{env_id} needs mujoco<3, but mujoco {_mujoco_version()} is installed; "
                f"use {env_id.rsplit('-v', 1)[0]}-v5 instead"
            )
        fail(f"cannot make environment {env_id!r}: {one_line(e)}")
    except Exception as e:  # noqa: BLE001 - any failure to build the env is a user error
        _refuse_a_game(env_id)
        fail(f"cannot make environment {env_id!r}: {one_line(e)}")
    finally:
        _mujoco_quiet[0] = False
    try:
        if not isinstance(env.action_space, gym.spaces.Box):
            _refuse_a_game(env_id)
            fail(f"{env_id} has a {type(env.action_space).__name__} action space; PPO here needs a continuous (Box) one")
        max_steps = env.spec.max_episode_steps if env.spec is not None else None
        return env.action_space, max_steps
    finally:
        env.close()


def _refuse_a_game(env_id: str) -> None:
    """An Atari or MinAtar id (registered or not: this script does not import their packages) is
    refused naming the script that takes it."""
    family = env_family(env_id)
    if family in ("atari", "minatar"):
        fail(f"{env_id} is {'an Atari' if family == 'atari' else 'a MinAtar'} game with discrete actions; this script "
             f"trains PPO on continuous-action envs such as HalfCheetah-v4: run dqn_atari_modsel.py --env-id {env_id}")


def _mujoco_version() -> str:
    try:
        import mujoco as mj

        return mj.__version__
    except Exception:  # noqa: BLE001
        return "(unknown)"


def game_family(env_id: str) -> str:
    """dqn_atari_modsel.py's kind of game: atari or minatar; ConfigurationError for an id it does
    not take."""
    family = env_family(env_id)
    if family in ("mujoco", "other"):
        kind = "a MuJoCo env" if family == "mujoco" else "not an Atari or MinAtar game"
        fail(f"{env_id} is {kind}; this script trains DQN on Atari games such as BreakoutNoFrameskip-v4 "
             f"and MinAtar games such as MinAtar/Breakout-v1"
             f"{f': run ppo_mujoco_modsel.py --env-id {env_id}' if family == 'mujoco' else ''}")
    return "minatar" if family == "minatar" or env_id.startswith("MinAtar/") else "atari"


def check_game_env(env_id: str) -> tuple[int, int, tuple[int, ...]]:
    """dqn_atari_modsel.py's env: make `env_id` once to validate it (ConfigurationError if it
    cannot be used). Returns (number of actions, the game's limit in agent steps, the shape of one
    stored frame)."""
    import gymnasium as gym

    if game_family(env_id) == "minatar":
        try:
            env = make_minatar_env(env_id, 0)
        except Exception as e:  # noqa: BLE001 - any failure to build the env is a user error
            fail(f"cannot make environment {env_id!r}: {one_line(e)}; the MinAtar games are "
                 f"MinAtar/<Asterix|Breakout|Freeway|Seaquest|SpaceInvaders>-v1")
        try:
            return int(env.action_space.n), MINATAR_GAME_STEPS, env.observation_space.shape
        finally:
            env.close()
    try:
        env = gym.make(env_id, obs_type="grayscale", disable_env_checker=True)
    except Exception as e:  # noqa: BLE001 - any failure to build the env is a user error
        # gymnasium suggests the game's newest id, which skips frames itself; name the one this script takes
        game = env_id.split("/")[-1].split("-v")[0].replace("NoFrameskip", "")
        wanted = f"{game}NoFrameskip-v4"
        hint = f"; use {wanted}" if wanted != env_id and wanted in gym.registry else ""
        fail(f"cannot make environment {env_id!r}: {one_line(e).split(' Please use')[0].rstrip('. ')}{hint}")
    try:
        import ale_py

        if not isinstance(env.unwrapped, ale_py.AtariEnv):
            fail(f"{env_id} is not an Atari (ALE) environment; use e.g. BreakoutNoFrameskip-v4")
        kwargs = env.spec.kwargs if env.spec is not None else {}
        if kwargs.get("frameskip", 1) != 1:
            fail(f"{env_id} skips frames itself; use the NoFrameskip-v4 id (this script does max-and-skip 4)")
        if not isinstance(env.action_space, gym.spaces.Discrete):
            fail(f"{env_id} has a {type(env.action_space).__name__} action space; DQN needs a discrete one")
        max_frames = kwargs.get("max_num_frames_per_episode") or 108000
        return int(env.action_space.n), int(max_frames) // 4, (84, 84)
    finally:
        env.close()
