#!/usr/bin/env bash
# The paper's second task, step-size selection for PPO on MuJoCo (Figure 2 and
# the selection-statistics figures): every env x seed, each of the six
# selectors over the five learning rates, plus each rate solo.
set -euo pipefail

SWEEP_NAME=ppo_step_size_selection
SWEEP_DESCRIPTION="PPO step-size selection: for every env and seed, one run of each selector over
--learning-rates, plus one solo run (--selector fixed) per rate."
SWEEP_DEFAULT_ENVS=(Humanoid-v4 HalfCheetah-v4 Pusher-v5)
SWEEP_DEFAULT_SELECTORS=(d3rb ed2rb corral classic ucb exp3)
SWEEP_DEFAULT_TIME=12:00:00
SWEEP_DEFAULT_MEM=4G
SWEEP_DEFAULT_CPUS=2
# shellcheck source=sweep_lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/sweep_lib.sh"
sweep_list_option learning-rates LEARNING_RATES "learning rates of the base agents" 1e-2 1e-3 1e-4 1e-5 1e-6
sweep_list_option agents AGENTS "base agents as ppo_mujoco_modsel.py --agents entries, instead of --learning-rates"
sweep_parse_args "$@"
for rate in "${LEARNING_RATES[@]}"; do
    [[ $rate =~ ^[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?$ ]] || sweep_die "--learning-rates takes positive numbers, got '$rate'"
done

sweep_agent_flags learning-rates lr LEARNING_RATES

# The paper's Algorithm 2: independent agents, each with its own policy (--no-shared-policy).
for env_id in "${ENVS[@]}"; do
    for seed in "${SEEDS[@]}"; do
        for selector in "${SELECTORS[@]}"; do
            sweep_add_job "$env_id-$selector-seed$seed" ppo_mujoco_modsel.py \
                --env-id "$env_id" --seed "$seed" --selector "$selector" --no-shared-policy \
                "${AGENT_FLAGS[@]}" --exp-name stepsel
        done
        ((NO_SOLO)) && continue
        for k in "${!SOLO_FLAGS[@]}"; do
            read -r -a solo <<<"${SOLO_FLAGS[$k]}"
            sweep_add_job "$env_id-solo-${SOLO_NAMES[$k]}-seed$seed" ppo_mujoco_modsel.py \
                --env-id "$env_id" --seed "$seed" --selector fixed --no-shared-policy \
                "${solo[@]}" --exp-name "stepsel-solo-${SOLO_NAMES[$k]}"
        done
    done
done
sweep_run
