# shellcheck shell=bash
# Shared by the three sweep scripts (source it; do not run it).
#
# A sweep script declares its own options and defaults, calls
# `sweep_parse_args "$@"`, builds its job list with `sweep_add_job NAME CMD...`
# (one full command line per run) and ends with `sweep_run`, which hands the
# list to a backend:
#   --dry-run        print the list and exit;
#   --backend local  run it here with -j parallel workers, one log per run;
#   --backend slurm  submit one `sbatch --array=0-(N-1)%K` job, one log per task.
# The generated command lines call the experiment scripts with absolute paths,
# so the jobs do not depend on the folder they start in.
#
# Every run has a fixed folder, RUNS_DIR/<job name> (--run-name), and both
# backends start it through scripts/sweep_task.sh, which skips a finished run and
# resumes one that has a checkpoint. So a requeued SLURM task, or the same sweep
# started again after an interruption, continues its runs instead of redoing them.

# 4.4: namerefs, and empty arrays that `set -u` accepts.
if ((BASH_VERSINFO[0] < 4 || (BASH_VERSINFO[0] == 4 && BASH_VERSINFO[1] < 4))); then
    echo "error: the sweep scripts need bash >= 4.4 (this is $BASH_VERSION)" >&2
    exit 2
fi

SWEEP_REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

sweep_die() { echo "error: $*" >&2; exit 2; }

# ---- option registry ---------------------------------------------------------
# Each sweep script registers the options that are its own, before parsing:
#   sweep_list_option  NAME VAR HELP DEFAULT...   (--NAME takes one or more values)
#   sweep_value_option NAME VAR HELP DEFAULT      (--NAME takes exactly one value)
SWEEP_LIST_OPTS=()
SWEEP_VALUE_OPTS=()
declare -A SWEEP_OPT_VAR=() SWEEP_OPT_HELP=() SWEEP_GIVEN=()

sweep_list_option() {
    local name=$1 var=$2 help=$3; shift 3
    SWEEP_LIST_OPTS+=("$name"); SWEEP_OPT_VAR[$name]=$var; SWEEP_OPT_HELP[$name]=$help
    declare -g -a "$var"
    local -n _list=$var
    _list=("$@")
}

sweep_value_option() {
    local name=$1 var=$2 help=$3 default=${4-}
    SWEEP_VALUE_OPTS+=("$name"); SWEEP_OPT_VAR[$name]=$var; SWEEP_OPT_HELP[$name]=$help
    declare -g "$var=$default"
}

# Defaults a sweep script sets before calling sweep_parse_args.
: "${SWEEP_NAME:?set SWEEP_NAME before sourcing sweep_lib.sh}"
SWEEP_DESCRIPTION=${SWEEP_DESCRIPTION:-}
SWEEP_DEFAULT_TIME=${SWEEP_DEFAULT_TIME:-24:00:00}
SWEEP_DEFAULT_MEM=${SWEEP_DEFAULT_MEM:-8G}
SWEEP_DEFAULT_CPUS=${SWEEP_DEFAULT_CPUS:-2}
SWEEP_DEFAULT_SIGNAL_GRACE=${SWEEP_DEFAULT_SIGNAL_GRACE:-300}

sweep_list_option envs ENVS "environment ids" "${SWEEP_DEFAULT_ENVS[@]}"
sweep_list_option seeds SEEDS "seeds" 1 2 3
sweep_list_option selectors SELECTORS "selectors (names from model_selectors.SELECTORS)" "${SWEEP_DEFAULT_SELECTORS[@]}"

sweep_usage() {
    local name unset_default="the experiment script's own"
    cat <<EOF
usage: $(basename "$0") [options] [-- extra args for every run]

$SWEEP_DESCRIPTION

Sweep options (lists take one or more values):
EOF
    for name in "${SWEEP_LIST_OPTS[@]}"; do
        local -n _list=${SWEEP_OPT_VAR[$name]}
        printf '  --%-22s %s (default: %s)\n' "$name V..." "${SWEEP_OPT_HELP[$name]}" "${_list[*]}"
    done
    for name in "${SWEEP_VALUE_OPTS[@]}"; do
        local -n _value=${SWEEP_OPT_VAR[$name]}
        printf '  --%-22s %s (default: %s)\n' "$name V" "${SWEEP_OPT_HELP[$name]}" "${_value:-$unset_default}"
    done
    cat <<EOF
  --total-timesteps N      step budget of every run (default: each experiment script's own)
  --runs-dir DIR           where the runs go, one folder per job: DIR/<job name> (default: runs/$SWEEP_NAME)
  --no-solo                skip the solo reference runs
  --python PY              interpreter for the runs (default: \$VIRTUAL_ENV's, else the repo's .venv, else python3)
  --log-dir DIR            per-run logs and the job list (default: RUNS_DIR/_sweep_logs/<date-time>)
  --dry-run                print the job list, one command per line, and exit (with --backend slurm:
                           first the batch script that would be submitted)

Backends:
  --backend local|slurm    where to run (default: local)
  -j, --jobs N             local: parallel runs (default: number of cores, $(sweep_ncores) here)
  --partition P            slurm: partition (default: the cluster's default)
  --time T                 slurm: time limit per run (default: $SWEEP_DEFAULT_TIME)
  --cpus-per-task N        slurm: CPUs per run (default: $SWEEP_DEFAULT_CPUS)
  --mem M                  slurm: memory per run (default: $SWEEP_DEFAULT_MEM)
  --gres G                 slurm: generic resources per run, e.g. gpu:1 (default: none)
  --max-concurrent K       slurm: at most K array tasks at once (default: 64)
  --signal-grace S         slurm: USR1 comes S seconds before the time limit (up to 60 s earlier): the
                           run ends its episode (given S/2 s: its --preempt-grace), checkpoints and
                           exits 75, and the task requeues itself to resume (default: $SWEEP_DEFAULT_SIGNAL_GRACE)
  --sbatch-arg ARG         slurm: one more raw sbatch option, e.g. --sbatch-arg=--account=rl (repeatable)
  --wait                   slurm: block until the array ends; non-zero exit naming failed tasks
  -h, --help               this help

Everything after '--' is appended to every run's command line (not --run-name, --runs-dir
or --resume: the sweep sets those).

Stopping and continuing: each run's folder is RUNS_DIR/<job name>, the same every time,
and each run starts through scripts/sweep_task.sh, which looks in it first: a run with
summary.json finished before and is skipped; one with checkpoint.ckpt is resumed
(--resume); a folder with neither (stopped before its first checkpoint, see the runs'
--checkpoint-every) is moved aside to <folder>.incomplete-<date-time> and the run starts
afresh. So running the same sweep again continues where it stopped; use another --runs-dir
for a different experiment.

Exit status 75: a run that gets SIGTERM or SIGUSR1 ends its episode (or drops it after
its --preempt-grace), writes a checkpoint and exits with status 75 ("stopped, resumable").
Locally, Ctrl-C stops the sweep that way. On SLURM a task that is requeued (scontrol
requeue, preemption) or nears its time limit resumes by itself (#SBATCH --requeue,
--signal=B:USR1@S); one that was cancelled or timed out resumes when the same sweep is
submitted again. Between SLURM's SIGTERM and its SIGKILL there are only KillWait seconds
(a cluster setting, 30 by default); a run killed before its new checkpoint resumes from
the one before.
EOF
}

# The base agents of a sweep: the script's shortcut list (--learning-rates, --architectures) unless
# --agents gives them as the experiment scripts' --agents entries. Sets AGENT_FLAGS (the flags of
# a selector run) and SOLO_FLAGS[k] (the flags of agent k alone).
sweep_agent_flags() {
    local shortcut=$1 key=$2; shift 2
    local -n _values=$1
    AGENT_FLAGS=() SOLO_FLAGS=() SOLO_NAMES=()
    if ((${#AGENTS[@]})); then
        [[ -z ${SWEEP_GIVEN[$shortcut]:-} ]] || sweep_die "give either --agents or --$shortcut, not both"
        AGENT_FLAGS=(--agents "${AGENTS[@]}")
        local k
        for k in "${!AGENTS[@]}"; do SOLO_FLAGS+=("--agents ${AGENTS[$k]}"); SOLO_NAMES+=("agent$k"); done
    else
        AGENT_FLAGS=(--"$shortcut" "${_values[@]}")
        local v
        for v in "${_values[@]}"; do SOLO_FLAGS+=("--$shortcut $v"); SOLO_NAMES+=("$key$v"); done
    fi
}

sweep_ncores() { nproc 2>/dev/null || getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1; }

# ---- parsing -----------------------------------------------------------------
BACKEND=local
JOBS=$(sweep_ncores)
DRY_RUN=0
TOTAL_TIMESTEPS=
RUNS_DIR=runs/$SWEEP_NAME
LOG_DIR=
NO_SOLO=0
PYTHON=
PARTITION=
TIME_LIMIT=$SWEEP_DEFAULT_TIME
CPUS_PER_TASK=$SWEEP_DEFAULT_CPUS
MEM=$SWEEP_DEFAULT_MEM
GRES=
MAX_CONCURRENT=64
SIGNAL_GRACE=$SWEEP_DEFAULT_SIGNAL_GRACE
SBATCH_ARGS=()
WAIT=0
EXTRA_ARGS=()

sweep_is_list_option() { local n; for n in "${SWEEP_LIST_OPTS[@]}"; do [[ $n == "$1" ]] && return 0; done; return 1; }
sweep_is_value_option() { local n; for n in "${SWEEP_VALUE_OPTS[@]}"; do [[ $n == "$1" ]] && return 0; done; return 1; }

sweep_abs_path() { if [[ $1 == /* ]]; then echo "$1"; else echo "$PWD/$1"; fi; }

sweep_positive_int() { [[ $2 =~ ^[1-9][0-9]*$ ]] || sweep_die "$1 must be a positive integer, got '$2'"; }

sweep_parse_args() {
    local opt value
    while (($#)); do
        opt=$1
        # Accept --opt=value as well as --opt value.
        if [[ $opt == --*=* ]]; then
            value=${opt#*=}; opt=${opt%%=*}
            shift
            set -- "$opt" "$value" "$@"
        fi
        case $opt in
            -h|--help) sweep_usage; exit 0 ;;
            --) shift; EXTRA_ARGS=("$@"); break ;;
            --dry-run) DRY_RUN=1; shift ;;
            --no-solo) NO_SOLO=1; shift ;;
            --wait) WAIT=1; shift ;;
            --backend|-j|--jobs|--total-timesteps|--runs-dir|--log-dir|--python|--partition|--time|--cpus-per-task|--mem|--gres|--max-concurrent|--signal-grace|--sbatch-arg)
                [[ $# -ge 2 && -n $2 ]] || sweep_die "$opt needs a value (see --help)"
                value=$2; shift 2
                case $opt in
                    --backend) [[ $value == local || $value == slurm ]] \
                        || sweep_die "unknown backend '$value' (choose from: local slurm)"; BACKEND=$value ;;
                    -j|--jobs) sweep_positive_int "$opt" "$value"; JOBS=$value ;;
                    --total-timesteps) sweep_positive_int "$opt" "$value"; TOTAL_TIMESTEPS=$value ;;
                    --runs-dir) RUNS_DIR=$value ;;
                    --log-dir) LOG_DIR=$value ;;
                    --python) PYTHON=$value ;;
                    --partition) PARTITION=$value ;;
                    --time) TIME_LIMIT=$value ;;
                    --cpus-per-task) sweep_positive_int "$opt" "$value"; CPUS_PER_TASK=$value ;;
                    --mem) MEM=$value ;;
                    --gres) GRES=$value ;;
                    --max-concurrent) sweep_positive_int "$opt" "$value"; MAX_CONCURRENT=$value ;;
                    --signal-grace) sweep_positive_int "$opt" "$value"
                        # sbatch takes at most 0xffff seconds here.
                        ((value <= 65535)) || sweep_die "$opt takes at most 65535 seconds, got $value"
                        SIGNAL_GRACE=$value ;;
                    --sbatch-arg) SBATCH_ARGS+=("$value") ;;
                esac ;;
            --*)
                local name=${opt#--}
                if sweep_is_list_option "$name"; then
                    local -n _list=${SWEEP_OPT_VAR[$name]}
                    _list=()
                    SWEEP_GIVEN[$name]=1
                    shift
                    while (($#)) && [[ $1 != --* && $1 != -j ]]; do _list+=("$1"); shift; done
                    ((${#_list[@]})) || sweep_die "$opt needs at least one value (an empty list runs nothing)"
                elif sweep_is_value_option "$name"; then
                    [[ $# -ge 2 && -n $2 && $2 != --* ]] || sweep_die "$opt needs a value (see --help)"
                    local -n _value=${SWEEP_OPT_VAR[$name]}
                    _value=$2; shift 2
                else
                    sweep_die "unknown option '$opt' (see --help; extra run arguments go after '--')"
                fi ;;
            *) sweep_die "unexpected argument '$opt' (see --help; extra run arguments go after '--')" ;;
        esac
    done

    local s
    for s in "${SEEDS[@]}"; do [[ $s =~ ^[0-9]+$ ]] || sweep_die "--seeds takes non-negative integers, got '$s'"; done
    if [[ $BACKEND == local && $WAIT == 1 ]]; then
        sweep_die "--wait only applies to --backend slurm (local runs always wait)"
    fi
    local arg
    for arg in "${EXTRA_ARGS[@]}"; do
        case $arg in
            --run-name|--run-name=*|--runs-dir|--runs-dir=*|--resume|--resume=*)
                sweep_die "'${arg%%=*}' cannot go after '--': the sweep gives each run its folder (--runs-dir DIR/<job name>) and resumes it itself" ;;
        esac
    done

    if [[ -z $PYTHON ]]; then
        if [[ -n ${VIRTUAL_ENV:-} && -x $VIRTUAL_ENV/bin/python ]]; then PYTHON=$VIRTUAL_ENV/bin/python
        elif [[ -x $SWEEP_REPO/.venv/bin/python ]]; then PYTHON=$SWEEP_REPO/.venv/bin/python
        else PYTHON=python3
        fi
    fi
    RUNS_DIR=$(sweep_abs_path "$RUNS_DIR")
    [[ -n $LOG_DIR ]] || LOG_DIR=$RUNS_DIR/_sweep_logs/$SWEEP_NAME-$(date +%Y%m%d-%H%M%S)
    LOG_DIR=$(sweep_abs_path "$LOG_DIR")
    sweep_check_selectors
}

# The selector names come from model_selectors.SELECTORS itself, so a typo
# fails here rather than in every queued job.
sweep_check_selectors() {
    local valid
    valid=$(cd "$SWEEP_REPO" && "$PYTHON" -c 'from model_selectors import SELECTORS; print(" ".join(SELECTORS))' 2>/dev/null) \
        || return 0
    sweep_check_choices selector "$valid" "${SELECTORS[@]}"
}

# Fails with one line when a requested value is not one the sweep knows about.
sweep_check_choices() {
    local what=$1 valid=$2 value; shift 2
    for value in "$@"; do
        [[ " $valid " == *" $value "* ]] || sweep_die "unknown $what '$value' (choose from: $valid)"
    done
}

# ---- job list ----------------------------------------------------------------
JOB_NAMES=()
JOB_LINES=()
JOB_DIRS=()
declare -A SWEEP_JOB_OF_DIR=()

# A job name as a file name: env ids like ALE/Pong-v5 hold a '/'.
sweep_safe_name() { echo "${1//[^A-Za-z0-9._=+-]/_}"; }

# sweep_add_job NAME SCRIPT ARGS...: one run; the python interpreter, the
# common flags and the pass-through arguments are added here. The run's folder
# is RUNS_DIR/NAME, so that a requeued task, or the sweep started again, finds it.
sweep_add_job() {
    local name=$1 script=$2; shift 2
    local run_name
    run_name=$(sweep_safe_name "$name")
    [[ -z ${SWEEP_JOB_OF_DIR[$run_name]:-} ]] \
        || sweep_die "jobs '${SWEEP_JOB_OF_DIR[$run_name]}' and '$name' would share the run folder $RUNS_DIR/$run_name"
    SWEEP_JOB_OF_DIR[$run_name]=$name
    local cmd=("$PYTHON" "$SWEEP_REPO/$script" "$@" --runs-dir "$RUNS_DIR" --run-name "$run_name" --no-progress)
    [[ -n $TOTAL_TIMESTEPS ]] && cmd+=(--total-timesteps "$TOTAL_TIMESTEPS")
    # Half the signal's lead for the episode in progress leaves the other half for the checkpoint.
    [[ $BACKEND == slurm ]] && cmd+=(--preempt-grace "$((SIGNAL_GRACE / 2))")
    cmd+=("${EXTRA_ARGS[@]}")
    local line
    printf -v line '%q ' "${cmd[@]}"
    JOB_NAMES+=("$name")
    JOB_LINES+=("${line% }")
    JOB_DIRS+=("$RUNS_DIR/$run_name")
}

sweep_log_name() { printf '%03d-%s.log' "$1" "$(sweep_safe_name "${JOB_NAMES[$1]}")"; }

# jobs.txt, runs.txt and logs.txt: line i+1 is job i's command, run folder and log.
sweep_write_job_files() {
    mkdir -p "$LOG_DIR"
    printf '%s\n' "${JOB_LINES[@]}" >"$LOG_DIR/jobs.txt"
    printf '%s\n' "${JOB_DIRS[@]}" >"$LOG_DIR/runs.txt"
    local i
    for i in "${!JOB_NAMES[@]}"; do sweep_log_name "$i"; echo; done >"$LOG_DIR/logs.txt"
}

# ---- backends ----------------------------------------------------------------
SWEEP_TASK=$SWEEP_REPO/scripts/sweep_task.sh

sweep_run() {
    local n=${#JOB_LINES[@]}
    ((n > 0)) || sweep_die "the job list is empty"
    if ((DRY_RUN)); then
        if [[ $BACKEND == slurm ]]; then
            sweep_slurm_check
            echo "# ---- $LOG_DIR/array.sbatch, submitted as: sbatch --parsable${SBATCH_ARGS[*]:+ ${SBATCH_ARGS[*]}} $LOG_DIR/array.sbatch ----"
            sweep_slurm_script
            echo "# ---- $LOG_DIR/jobs.txt: array task i runs line i+1 ----"
        fi
        printf '%s\n' "${JOB_LINES[@]}"
        echo "# $n runs ($SWEEP_NAME)" >&2
        exit 0
    fi
    case $BACKEND in
        local) sweep_run_local ;;
        slurm) sweep_run_slurm ;;
    esac
}

# Ctrl-C (or TERM): the runs get SIGTERM, finish their episode, checkpoint and
# exit 75; waiting for them means that on return every run can be resumed.
SWEEP_RUNNING_PIDS=()
sweep_stop_local() {
    trap - INT TERM
    local pid stopping=()
    for pid in "${SWEEP_RUNNING_PIDS[@]}"; do
        if [[ -n $pid ]] && kill -TERM "$pid" 2>/dev/null; then stopping+=("$pid"); fi
    done
    if ((${#stopping[@]})); then
        echo "interrupted: ${#stopping[@]} running runs finish their episode and write a checkpoint (Ctrl-C again to leave them to it)" >&2
        for pid in "${stopping[@]}"; do wait "$pid" 2>/dev/null || true; done
    fi
    echo "error: interrupted; run the same command again to continue (logs in $LOG_DIR)" >&2
    exit 130
}

# A 0.3 s pause inside the shell itself. With an external `sleep`, a Ctrl-C that lands just as
# sleep exits normally is taken by bash as handled by its child and dropped, trap and all.
sweep_pause() {
    [[ -n ${SWEEP_PAUSE_FD:-} ]] || exec {SWEEP_PAUSE_FD}<> <(:)
    read -r -t 0.3 -u "$SWEEP_PAUSE_FD" _ || true
}

sweep_run_local() {
    local n=${#JOB_LINES[@]} next=0 done_count=0 i pid rc dir
    local -a start_of note failed=()
    sweep_write_job_files
    echo "$SWEEP_NAME: $n runs, $JOBS at a time, runs in $RUNS_DIR, logs in $LOG_DIR"
    trap sweep_stop_local INT TERM
    while ((done_count < n)); do
        # Fill free worker slots.
        while ((next < n)) && (($(sweep_count_running) < JOBS)); do
            # What sweep_task.sh will do, for the report only.
            dir=${JOB_DIRS[next]} note[next]=
            if [[ -f $dir/summary.json ]]; then note[next]="finished before, skipped"
            elif [[ -f $dir/checkpoint.ckpt ]]; then note[next]="resumed"
            fi
            bash "$SWEEP_TASK" "$dir" "${JOB_LINES[next]}" >>"$LOG_DIR/$(sweep_log_name "$next")" 2>&1 </dev/null &
            start_of[next]=$SECONDS
            SWEEP_RUNNING_PIDS[next]=$!
            next=$((next + 1))
        done
        sweep_pause
        for i in "${!SWEEP_RUNNING_PIDS[@]}"; do
            pid=${SWEEP_RUNNING_PIDS[i]}
            [[ -z $pid ]] && continue
            kill -0 "$pid" 2>/dev/null && continue
            rc=0; wait "$pid" || rc=$?
            unset 'SWEEP_RUNNING_PIDS[i]'
            done_count=$((done_count + 1))
            if ((rc == 0)); then
                echo "[$done_count/$n] ok      ${JOB_NAMES[i]} ($((SECONDS - start_of[i])) s${note[i]:+, ${note[i]}})"
            elif ((rc == 75)); then
                echo "[$done_count/$n] STOPPED ${JOB_NAMES[i]} (exit 75: stopped by a signal after a checkpoint; run the sweep again to resume it)"
                failed+=("${JOB_NAMES[i]}")
            else
                echo "[$done_count/$n] FAILED  ${JOB_NAMES[i]} (exit $rc; log: $LOG_DIR/$(sweep_log_name "$i"))"
                failed+=("${JOB_NAMES[i]}")
            fi
        done
    done
    trap - INT TERM
    if ((${#failed[@]})); then
        echo "error: ${#failed[@]} of $n runs failed: $(sweep_join ', ' "${failed[@]}") (logs in $LOG_DIR)" >&2
        exit 1
    fi
    echo "$SWEEP_NAME: all $n runs finished; plot with: $PYTHON $SWEEP_REPO/scripts/plot_results.py --runs-dir $RUNS_DIR"
}

sweep_count_running() { local c=0 i; for i in "${!SWEEP_RUNNING_PIDS[@]}"; do [[ -n ${SWEEP_RUNNING_PIDS[i]} ]] && c=$((c + 1)); done; echo $c; }

sweep_join() { local sep=$1 out=$2; shift 2; local x; for x in "$@"; do out+="$sep$x"; done; echo "$out"; }

# #SBATCH lines split on white space, so the values have to be free of it.
sweep_slurm_check() {
    local what value
    for what in "--partition:$PARTITION" "--time:$TIME_LIMIT" "--mem:$MEM" "--gres:$GRES" "--job-name:$SWEEP_NAME"; do
        value=${what#*:}
        [[ $value != *[[:space:]\"\']* ]] || sweep_die "${what%%:*} '$value' cannot go into an #SBATCH line (white space or quotes)"
    done
    [[ $LOG_DIR != *[\"\\]* ]] || sweep_die "--log-dir '$LOG_DIR' cannot go into an #SBATCH line (a quote or backslash)"
    # SLURM may send the signal up to 60 s early; a task signalled as it starts
    # would requeue itself over and over.
    local limit
    limit=$(sweep_time_seconds "$TIME_LIMIT")
    if [[ -n $limit ]] && ((SIGNAL_GRACE + 60 >= limit)); then
        sweep_die "--signal-grace $SIGNAL_GRACE leaves no time to run within --time $TIME_LIMIT (SLURM may signal up to 60 s early): choose a grace below $((limit - 60)) s, or a longer --time"
    fi
}

# Seconds in a SLURM time limit (M, M:S, H:M:S, D-H, D-H:M, D-H:M:S); empty
# for anything else (UNLIMITED...), which sbatch judges itself.
sweep_time_seconds() {
    local t=$1 d=0 f
    if [[ $t =~ ^([0-9]+)-(.*)$ ]]; then
        d=$((10#${BASH_REMATCH[1]})); t=${BASH_REMATCH[2]}
        [[ $t =~ ^[0-9]+(:[0-9]+){0,2}$ ]] || return 0
        IFS=: read -r -a f <<<"$t"
        echo $((d * 86400 + 10#${f[0]} * 3600 + 10#${f[1]:-0} * 60 + 10#${f[2]:-0}))
    elif [[ $t =~ ^[0-9]+(:[0-9]+){0,2}$ ]]; then
        IFS=: read -r -a f <<<"$t"
        case ${#f[@]} in
            1) echo $((10#${f[0]} * 60)) ;;
            2) echo $((10#${f[0]} * 60 + 10#${f[1]})) ;;
            3) echo $((10#${f[0]} * 3600 + 10#${f[1]} * 60 + 10#${f[2]})) ;;
        esac
    fi
}

# The batch script of the array: resources and signals as #SBATCH lines, then
# one run per task through sweep_task.sh (so a requeued task resumes its run).
sweep_slurm_script() {
    local n=${#JOB_LINES[@]}
    echo '#!/usr/bin/env bash'
    echo "#SBATCH --job-name=$SWEEP_NAME"
    echo "#SBATCH --array=0-$((n - 1))%$MAX_CONCURRENT"
    echo "#SBATCH --output=\"$LOG_DIR/slurm-%A_%a.out\""
    echo "#SBATCH --open-mode=append"
    echo "#SBATCH --time=$TIME_LIMIT"
    echo "#SBATCH --cpus-per-task=$CPUS_PER_TASK"
    echo "#SBATCH --mem=$MEM"
    [[ -n $PARTITION ]] && echo "#SBATCH --partition=$PARTITION"
    [[ -n $GRES ]] && echo "#SBATCH --gres=$GRES"
    echo "#SBATCH --signal=B:USR1@$SIGNAL_GRACE"
    echo "#SBATCH --requeue"
    echo "# written by $SWEEP_NAME; the runs' folders are in $RUNS_DIR"
    printf 'logs=%q\n' "$LOG_DIR"
    printf 'sweep_task=%q\n' "$SWEEP_TASK"
    cat <<'EOF'
#
# Task i runs line i+1 of jobs.txt through sweep_task.sh, with its run folder
# (line i+1 of runs.txt) and its log (line i+1 of logs.txt). sweep_task.sh looks
# in the folder first: with summary.json the run finished before (exit 0); with
# checkpoint.ckpt the line runs with --resume FOLDER appended; a folder with
# neither is moved aside to FOLDER.incomplete-<date-time> and the run starts
# afresh. So a task that runs again resumes its run. task-i.rc keeps the exit
# status in case scontrol has forgotten the task by the time the sweep asks.
#
# Signals. Near the time limit SLURM sends USR1 to this shell alone (B:); it is
# passed on to the run, which stops at its next round boundary, checkpoints and
# exits 75, and the task then requeues itself. scontrol requeue, scancel and
# preemption instead send TERM to every process of the task (and KILL KillWait
# seconds later): the run checkpoints and exits 75 as well, and SLURM decides
# whether the task runs again, so after a TERM this script never requeues (a
# second requeue of the same task is refused).
set -u
task=$SLURM_ARRAY_TASK_ID
row() { sed -n "$((task + 1))p" "$logs/$1"; }
line=$(row jobs.txt)
run_dir=$(row runs.txt)
log=$logs/$(row logs.txt)
started="task $task of job $SLURM_ARRAY_JOB_ID on $(hostname)"
((${SLURM_RESTART_COUNT:-0} == 0)) || started+=", restart $SLURM_RESTART_COUNT"
echo "$started: $line" >>"$log"

child='' usr1=0 term=0 interrupted=0
pass_on() {
    interrupted=1
    if [[ -n $child ]]; then kill -s "$1" "$child" 2>/dev/null || true; fi
}
trap 'usr1=1; pass_on USR1' USR1
trap 'term=1; pass_on TERM' TERM
bash "$sweep_task" "$run_dir" "$line" >>"$log" 2>&1 </dev/null &
child=$!
# A signal that came before the run started must reach it all the same.
if ((term)); then pass_on TERM; elif ((usr1)); then pass_on USR1; fi

# wait returns 128+n as soon as a trapped signal arrives, while the run goes
# on; only a wait that no trap cut short returns the run's own exit status.
while :; do
    interrupted=0
    wait "$child"
    rc=$?
    ((interrupted)) || break
done
echo "$rc" >"$logs/task-$task.rc"

# 138 (killed by the USR1 itself) means the run had not set up its handler yet,
# and its folder is as it was: resuming it is just as right.
if ((usr1 && !term)) && [[ $rc == 75 || $rc == 138 ]]; then
    echo "sweep: time limit near: requeueing task $task (job $SLURM_JOB_ID) to resume its run" >>"$log"
    scontrol requeue "$SLURM_JOB_ID" >>"$log" 2>&1
    requeued=$?
    # SLURM answers a requeue with a TERM to every process of the task, scontrol
    # too if it is still running; either way this shell has nothing left to do.
    if ((requeued == 0 || term)); then exit "$rc"; fi
    echo "sweep: scontrol requeue failed; submit the sweep again to resume the run" >>"$log"
fi
exit "$rc"
EOF
}

sweep_run_slurm() {
    local n=${#JOB_LINES[@]}
    command -v sbatch >/dev/null || sweep_die "sbatch not found: --backend slurm needs a SLURM cluster (scripts/slurm_cluster.sh starts one on this machine)"
    sweep_slurm_check
    sweep_write_job_files
    local script=$LOG_DIR/array.sbatch
    sweep_slurm_script >"$script"
    local args=(--parsable "${SBATCH_ARGS[@]}")
    local job_id
    job_id=$(sbatch "${args[@]}" "$script") || sweep_die "sbatch refused the array job (see the #SBATCH lines of $script${SBATCH_ARGS[*]:+ and: ${SBATCH_ARGS[*]}})"
    job_id=${job_id%%;*}
    echo "$job_id" >"$LOG_DIR/job_id"
    echo "submitted array job $job_id: $n runs ($SWEEP_NAME), at most $MAX_CONCURRENT at once"
    echo "  logs: $LOG_DIR   runs: $RUNS_DIR   follow: squeue -j $job_id"
    ((WAIT)) || return 0

    while [[ -n $(squeue -h -j "$job_id" -o %i 2>/dev/null) ]]; do sleep 2; done
    local i state code failed=() records resumable=0
    records=$(scontrol -o show job "$job_id" 2>/dev/null || true)
    for i in "${!JOB_LINES[@]}"; do
        state=$(grep -E "ArrayJobId=$job_id ArrayTaskId=$i " <<<"$records" | grep -oE 'JobState=[A-Z_]+' | cut -d= -f2 || true)
        code=$(grep -E "ArrayJobId=$job_id ArrayTaskId=$i " <<<"$records" | grep -oE 'ExitCode=[0-9:]+' | cut -d= -f2 || true)
        if [[ -z $state ]]; then
            # scontrol forgets finished tasks after MinJobAge; fall back to the task's own record.
            code=$(cat "$LOG_DIR/task-$i.rc" 2>/dev/null || echo none)
            state=$([[ $code == 0 ]] && echo COMPLETED || echo UNKNOWN)
        fi
        if [[ $state != COMPLETED ]]; then
            failed+=("task $i ${JOB_NAMES[i]} ($state, exit $code)")
            [[ $code == 75 || $code == 75:* ]] && resumable=1
        fi
    done
    if ((${#failed[@]})); then
        echo "error: ${#failed[@]} of $n tasks of job $job_id failed: $(sweep_join '; ' "${failed[@]}") (logs in $LOG_DIR)" >&2
        ((resumable)) && echo "exit 75: the run stopped on a signal after writing a checkpoint; submit the same sweep again to resume it" >&2
        exit 1
    fi
    echo "job $job_id: all $n tasks completed; plot with: $PYTHON $SWEEP_REPO/scripts/plot_results.py --runs-dir $RUNS_DIR"
}
