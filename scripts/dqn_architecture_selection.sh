#!/usr/bin/env bash
# The paper's first task, neural-architecture selection for DQN on Atari
# (Figure 1, Table 1): every game x seed, the selector(s) over the
# architectures, plus each architecture solo ("independent execution").
set -euo pipefail

SWEEP_NAME=dqn_architecture_selection
SWEEP_DESCRIPTION="DQN architecture selection: for every env and seed, one run of each selector over
--architectures, plus one solo run (--selector fixed) per architecture."
SWEEP_DEFAULT_ENVS=(BreakoutNoFrameskip-v4 MsPacmanNoFrameskip-v4 AsterixNoFrameskip-v4 PongNoFrameskip-v4)
SWEEP_DEFAULT_SELECTORS=(d3rb)
# 10M steps of DQN; three 1M-transition frame buffers take about 21 GB.
SWEEP_DEFAULT_TIME=3-00:00:00
SWEEP_DEFAULT_MEM=32G
SWEEP_DEFAULT_CPUS=4
# At the time limit: half for an Atari episode to end, half to write three replay
# memories (21 GB; ~45 s at 470 MB/s, minutes on a slow shared disk).
SWEEP_DEFAULT_SIGNAL_GRACE=900
# shellcheck source=sweep_lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/sweep_lib.sh"
sweep_list_option architectures ARCHITECTURES "Q-network architectures of the base agents (shallow nature tiny)" shallow nature tiny
sweep_list_option agents AGENTS "base agents as dqn_atari_modsel.py --agents entries, instead of --architectures"
sweep_parse_args "$@"
sweep_check_choices architecture "shallow nature tiny" "${ARCHITECTURES[@]}"
sweep_agent_flags architectures "" ARCHITECTURES

for env_id in "${ENVS[@]}"; do
    for seed in "${SEEDS[@]}"; do
        for selector in "${SELECTORS[@]}"; do
            # the paper's set-up: each architecture learns from its own games only
            sweep_add_job "$env_id-$selector-seed$seed" dqn_atari_modsel.py \
                --env-id "$env_id" --seed "$seed" --selector "$selector" --no-share-replay \
                "${AGENT_FLAGS[@]}" --exp-name archsel
        done
        ((NO_SOLO)) && continue
        for k in "${!SOLO_FLAGS[@]}"; do
            read -r -a solo <<<"${SOLO_FLAGS[$k]}"
            sweep_add_job "$env_id-solo-${SOLO_NAMES[$k]}-seed$seed" dqn_atari_modsel.py \
                --env-id "$env_id" --seed "$seed" --selector fixed \
                "${solo[@]}" --exp-name "archsel-solo-${SOLO_NAMES[$k]}"
        done
    done
done
sweep_run
