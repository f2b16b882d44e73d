"""--bf16 for dqn_atari_modsel.py: the check that the device has bfloat16 kernels, made before
anything is built, and the networks' bfloat16 copies.

The convolutions and matrix products run in bfloat16 (AMX tiles on recent Xeons); the master
weights, Adam's moments, the TD target and the loss stay float32. Autocast would cast every weight
again at every forward pass, which costs a batch-1 forward more than bfloat16 saves, and the
gradient step casts what acting has just cast. So both networks keep a bfloat16 copy, cast once
per change of their weights: the Q-network's copy acts and carries the gradient step, whose
bfloat16 gradients go to the float32 weights. Every number is the one autocast gives
(tests/test_dqn_atari.py)."""

from __future__ import annotations

import copy
import sys

import torch
import torch.nn as nn

from command_line import fail


def bf16_copies(args, q_network: nn.Module, target_network: nn.Module, channels_last: bool):
    """(the Q-network's trainable bfloat16 copy, the target's), or (None, None) without --bf16."""
    if not args.bf16:
        return None, None
    return bfloat16_copy(q_network, channels_last, trainable=True), bfloat16_copy(target_network, channels_last)


def bfloat16_copy(network: nn.Module, channels_last: bool, trainable: bool = False) -> nn.Module:
    """A bfloat16 copy of `network` (--bf16); `trainable` keeps gradients on its weights."""
    twin = copy.deepcopy(network).to(torch.bfloat16).requires_grad_(trainable)
    return twin.to(memory_format=torch.channels_last) if channels_last else twin


def refresh_copy(twin: nn.Module, network: nn.Module) -> None:
    with torch.no_grad():
        for mine, theirs in zip(twin.parameters(), network.parameters()):
            mine.copy_(theirs)


def cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo (None where there is no such file)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return None


NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def check_bf16(args) -> str:
    """--bf16 needs bfloat16 kernels on the device the run will use: decided before anything is
    built. Returns the precision summary.json records."""
    if not args.bf16:
        return "float32"
    if args.cuda and torch.cuda.is_available():
        if not torch.cuda.is_bf16_supported():
            fail(f"--bf16: this GPU ({torch.cuda.get_device_name()}) has no bfloat16 support; run without --bf16")
        return "bfloat16 autocast"
    if not (torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()):
        fail("--bf16: this CPU has no bfloat16 instructions (AVX-512 BF16 or AMX); run without --bf16")
    flags = cpu_flags()
    if flags is not None and not flags.intersection(NATIVE_BF16_FLAGS):
        # oneDNN still runs bf16 on plain AVX-512, converting in software: same numbers, slower
        print("warning: --bf16: this CPU has no AMX or AVX512_BF16 units, so bfloat16 is emulated and slower "
              "than float32 here; drop --bf16 for speed", file=sys.stderr, flush=True)
        return "bfloat16 autocast (emulated: no AMX or AVX512_BF16)"
    return "bfloat16 autocast"


def set_precision(args) -> str:
    """--bf16's check, and on a CPU denormals flushed to zero; returns the precision in words."""
    precision = check_bf16(args)
    if args.bf16 and not (args.cuda and torch.cuda.is_available()):
        # Denormal floats take the CPU's slow path: once a network has trained for a while,
        # the gradient step is far slower with them. Flushing them to zero (FTZ/DAZ) must
        # happen before torch starts its worker threads, which inherit this thread's mode.
        torch.set_flush_denormal(True)
        precision += ", denormals flushed to zero"
    return precision
