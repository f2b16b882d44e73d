#!/usr/bin/env bash
# The paper's third task, self-model selection: identical base agents that
# differ only in their seed, against one solo agent of the same configuration.
# Atari ids (...NoFrameskip-v4) go to dqn_atari_modsel.py, the others to
# ppo_mujoco_modsel.py.
set -euo pipefail

SWEEP_NAME=self_model_selection
SWEEP_DESCRIPTION="Self-model selection: for every env and seed, each selector over identical copies of
one agent (DQN: --dqn-copies x --dqn-architecture; PPO: --ppo-copies x --ppo-learning-rate),
plus that agent solo. Atari ids run DQN, the others PPO."
SWEEP_DEFAULT_ENVS=(BreakoutNoFrameskip-v4 MsPacmanNoFrameskip-v4 AsterixNoFrameskip-v4 PongNoFrameskip-v4
    Humanoid-v4 HalfCheetah-v4 Pusher-v5)
SWEEP_DEFAULT_SELECTORS=(d3rb)
SWEEP_DEFAULT_TIME=3-00:00:00
SWEEP_DEFAULT_MEM=32G
SWEEP_DEFAULT_CPUS=4
# At the time limit: half for an Atari episode to end, half to write three replay
# memories (21 GB; ~45 s at 470 MB/s, minutes on a slow shared disk).
SWEEP_DEFAULT_SIGNAL_GRACE=900
# shellcheck source=sweep_lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/sweep_lib.sh"
sweep_value_option dqn-architecture DQN_ARCHITECTURE "architecture of the DQN copies" nature
sweep_value_option dqn-copies DQN_COPIES "number of DQN copies" 3
sweep_value_option ppo-learning-rate PPO_LEARNING_RATE "learning rate of the PPO copies" 3e-4
sweep_value_option ppo-copies PPO_COPIES "number of PPO copies" 5
sweep_parse_args "$@"
sweep_check_choices architecture "shallow nature tiny" "$DQN_ARCHITECTURE"
sweep_positive_int --dqn-copies "$DQN_COPIES"
sweep_positive_int --ppo-copies "$PPO_COPIES"

for env_id in "${ENVS[@]}"; do
    if [[ $env_id == *NoFrameskip* ]]; then
        # the paper's set-up: each copy learns from its own data only
        script=dqn_atari_modsel.py agent_flag=--architectures agent=$DQN_ARCHITECTURE copies=$DQN_COPIES
        own_data=(--no-share-replay)
    else
        script=ppo_mujoco_modsel.py agent_flag=--learning-rates agent=$PPO_LEARNING_RATE copies=$PPO_COPIES
        own_data=(--no-shared-policy)
    fi
    tag=$agent
    [[ $script == ppo_* ]] && tag=lr$agent
    copies_list=()
    for ((i = 0; i < copies; i++)); do copies_list+=("$agent"); done
    for seed in "${SEEDS[@]}"; do
        for selector in "${SELECTORS[@]}"; do
            sweep_add_job "$env_id-$selector-${tag}-x$copies-seed$seed" "$script" \
                --env-id "$env_id" --seed "$seed" --selector "$selector" "${own_data[@]}" \
                "$agent_flag" "${copies_list[@]}" --exp-name "selfsel-${tag}-x$copies"
        done
        ((NO_SOLO)) && continue
        sweep_add_job "$env_id-solo-$tag-seed$seed" "$script" \
            --env-id "$env_id" --seed "$seed" --selector fixed \
            "$agent_flag" "$agent" --exp-name "selfsel-solo-$tag"
    done
done
sweep_run
