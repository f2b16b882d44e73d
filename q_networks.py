"""The base agents' Q-networks for dqn_atari_modsel.py: the paper's three (its appendix, Figure
"base architectures": shallow B1, nature B2, tiny B3) on Atari's stacks of four 84x84 frames;
on MinAtar, Young & Tian's network and two that differ from it as the paper's three differ
(depth, width). The script's QNetwork stacks the layers named here."""

from __future__ import annotations

import torch.nn as nn

ATARI_ARCHITECTURES = ("shallow", "nature", "tiny")
MINATAR_ARCHITECTURES = ("minatar", "minatar_deep", "minatar_tiny")
ARCHITECTURES = ATARI_ARCHITECTURES + MINATAR_ARCHITECTURES


def build_q_layers(arch: str, num_actions: int, in_channels: int = 4) -> list[nn.Module]:
    """`in_channels`: the stack of 4 frames on Atari, a MinAtar game's channels otherwise."""
    if arch == "shallow":  # B1
        return [
            nn.Conv2d(4, 16, 8, stride=4), nn.ReLU(), nn.Flatten(),
            nn.Linear(6400, 256), nn.ReLU(),
            nn.Linear(256, num_actions),
        ]
    if arch == "nature":  # B2, the Nature-DQN network (CleanRL's QNetwork)
        return [
            nn.Conv2d(4, 32, 8, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(), nn.Flatten(),
            nn.Linear(3136, 512), nn.ReLU(),
            nn.Linear(512, num_actions),
        ]
    if arch == "tiny":  # B3
        return [
            nn.Conv2d(4, 8, 8, stride=4), nn.ReLU(),
            nn.Conv2d(8, 8, 4, stride=2), nn.ReLU(),
            nn.Conv2d(8, 8, 3, stride=1), nn.ReLU(), nn.Flatten(),
            nn.Linear(392, 32), nn.ReLU(),
            nn.Linear(32, num_actions),
        ]
    if arch == "minatar":  # MinAtar's reference DQN network (10x10 -> 8x8)
        return [
            nn.Conv2d(in_channels, 16, 3, stride=1), nn.ReLU(), nn.Flatten(),
            nn.Linear(1024, 128), nn.ReLU(),
            nn.Linear(128, num_actions),
        ]
    if arch == "minatar_deep":  # deeper, with a wider hidden layer, as nature is beside shallow
        return [
            nn.Conv2d(in_channels, 16, 3, stride=1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=1), nn.ReLU(), nn.Flatten(),
            nn.Linear(512, 256), nn.ReLU(),
            nn.Linear(256, num_actions),
        ]
    if arch == "minatar_tiny":  # as deep, far narrower, as tiny is beside nature
        return [
            nn.Conv2d(in_channels, 8, 3, stride=1), nn.ReLU(),
            nn.Conv2d(8, 8, 3, stride=1), nn.ReLU(),
            nn.Conv2d(8, 8, 3, stride=1), nn.ReLU(), nn.Flatten(),
            nn.Linear(128, 32), nn.ReLU(),
            nn.Linear(32, num_actions),
        ]
    raise ValueError(f"unknown architecture {arch!r}; valid: {', '.join(ARCHITECTURES)}")
