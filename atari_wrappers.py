"""The DeepMind Atari preprocessing, small, for ONE gymnasium 1.x env (dqn_atari_modsel.make_env
stacks them): CleanRL's wrappers, written for a single env with ALE's own grayscale screen."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np

cv2.setNumThreads(1)  # a single 210x160 resize: threads only add overhead


class GameStats(gym.Wrapper):
    """Innermost: the whole game's unclipped score (all lives, every frame), like CleanRL's
    innermost RecordEpisodeStatistics, and whether the real game has ended."""

    def __init__(self, env):
        super().__init__(env)
        self.score = 0.0
        self.over = False
        self.final_score = float("nan")
        self.resets = 0

    def reset(self, **kwargs):
        self.score, self.over = 0.0, False
        self.resets += 1
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.score += float(reward)
        if terminated or truncated:
            self.over, self.final_score = True, self.score
        return obs, reward, terminated, truncated, info


class NoopReset(gym.Wrapper):
    """On a real reset, take a random number (1..noop_max) of no-ops."""

    def __init__(self, env, noop_max: int = 30):
        super().__init__(env)
        self.noop_max = noop_max
        assert env.unwrapped.get_action_meanings()[0] == "NOOP"

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        noops = int(self.unwrapped.np_random.integers(1, self.noop_max + 1))
        for _ in range(noops):
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset()
        return obs, info


class MaxAndSkip(gym.Wrapper):
    """Repeat the action `skip` frames, sum the rewards, max-pool the last two frames."""

    def __init__(self, env, skip: int = 4):
        super().__init__(env)
        self.skip = skip
        self._buf = np.zeros((2, *env.observation_space.shape), dtype=np.uint8)

    def step(self, action):
        total, terminated, truncated, info = 0.0, False, False, {}
        buf, skip = self._buf, self.skip
        for i in range(skip):
            obs, reward, terminated, truncated, info = self.env.step(action)
            if i == skip - 2:
                buf[0] = obs
            elif i == skip - 1:
                buf[1] = obs
            total += float(reward)
            if terminated or truncated:
                break
        return np.maximum(buf[0], buf[1]), total, terminated, truncated, info


class EpisodicLife(gym.Wrapper):
    """Life loss is terminal for learning; the real reset only happens at game over."""

    def __init__(self, env):
        super().__init__(env)
        self.lives = 0
        self.was_real_done = True

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.was_real_done = terminated or truncated
        lives = self.unwrapped.ale.lives()
        if 0 < lives < self.lives:
            terminated = True
        self.lives = lives
        return obs, reward, terminated, truncated, info

    def reset(self, **kwargs):
        if self.was_real_done:
            obs, info = self.env.reset(**kwargs)
        else:  # soft reset: a no-op step to get going after the lost life
            obs, _, _, _, info = self.env.step(0)
        self.lives = self.unwrapped.ale.lives()
        return obs, info


class FireReset(gym.Wrapper):
    """Press FIRE (then action 2) on reset, for games that wait for it."""

    def reset(self, **kwargs):
        self.env.reset(**kwargs)
        obs, _, terminated, truncated, info = self.env.step(1)
        if terminated or truncated:
            self.env.reset(**kwargs)
        obs, _, terminated, truncated, info = self.env.step(2)
        if terminated or truncated:
            obs, info = self.env.reset(**kwargs)
        return obs, info


class WarpFrame(gym.ObservationWrapper):
    """84x84 grayscale, cv2 INTER_AREA."""

    def __init__(self, env, size: int = 84):
        super().__init__(env)
        self.size = size
        self.observation_space = gym.spaces.Box(0, 255, (size, size), dtype=np.uint8)

    def observation(self, frame):
        return cv2.resize(frame, (self.size, self.size), interpolation=cv2.INTER_AREA)


class MinAtarFrames(gym.ObservationWrapper):
    """A MinAtar grid (10, 10, C) of booleans as (C, 10, 10) uint8 of 0 and 255: channels first
    for the convolution, and on the Atari frames' scale, so that the one x / 255 of QNetwork
    gives MinAtar's own 0/1 inputs."""

    def __init__(self, env):
        super().__init__(env)
        h, w, c = env.observation_space.shape
        self.observation_space = gym.spaces.Box(0, 255, (c, h, w), np.uint8)

    def observation(self, grid):
        return np.ascontiguousarray(np.moveaxis(grid, -1, 0)).view(np.uint8) * np.uint8(255)
