#!/usr/bin/env bash
# One run of a sweep, as both backends of sweep_lib.sh start it:
#
#   sweep_task.sh RUN_DIR COMMAND_LINE
#
# COMMAND_LINE is one line of the sweep's jobs.txt, a shell-quoted command whose
# --runs-dir and --run-name name RUN_DIR. What is already in RUN_DIR decides
# what happens, so that a requeued SLURM task, or the same sweep started again,
# carries on where the run stopped instead of starting it over:
#   summary.json          the run finished before: nothing to do, exit 0;
#   checkpoint.ckpt       continue it: COMMAND_LINE --resume RUN_DIR;
#   neither               it was stopped before its first checkpoint: move the
#                         folder aside to RUN_DIR.incomplete-<date-time> (kept,
#                         never deleted) and start the run afresh;
#   no folder             start the run.
# The run replaces this shell (exec), so a signal sent to this process reaches
# the run itself, and this process's exit status is the run's (75: stopped by a
# signal after writing a checkpoint, to be resumed).
set -euo pipefail

if [[ $# -ne 2 || -z $1 || -z $2 ]]; then
    echo "usage: $(basename "$0") RUN_DIR COMMAND_LINE" >&2
    exit 2
fi
run_dir=${1%/} line=$2

say() { echo "sweep_task: $*"; }

if [[ -f $run_dir/summary.json ]]; then
    say "$run_dir finished before (it has summary.json); not running it again"
    exit 0
fi

# checkpoint.prev.ckpt alone never happens in a run's normal course; --resume
# then says how to recover it, which beats silently starting over.
if [[ -f $run_dir/checkpoint.ckpt || -f $run_dir/checkpoint.prev.ckpt ]]; then
    say "resuming $run_dir from its checkpoint"
    eval "exec $line --resume $(printf '%q' "$run_dir")"
fi

if [[ -e $run_dir ]]; then
    aside=$run_dir.incomplete-$(date +%Y%m%d-%H%M%S)
    n=1
    while [[ -e $aside ]]; do aside=$run_dir.incomplete-$(date +%Y%m%d-%H%M%S)-$n; n=$((n + 1)); done
    mv -- "$run_dir" "$aside"
    say "$run_dir has no checkpoint (stopped before its first one): moved it to $aside; starting afresh"
else
    say "starting $run_dir"
fi
eval "exec $line"
