#!/usr/bin/env bash
# A real single-node SLURM cluster on this machine, for CI and for trying the
# sweep scripts' `--backend slurm` without a cluster.
#
#   scripts/slurm_cluster.sh install            # apt-get install slurm-wlm munge (Debian/Ubuntu, root)
#   scripts/slurm_cluster.sh start [--dir DIR]  # munged + slurmctld + slurmd, config in DIR
#   eval "$(scripts/slurm_cluster.sh env [--dir DIR])"   # export SLURM_CONF for sbatch/squeue/scontrol
#   scripts/slurm_cluster.sh status [--dir DIR]
#   scripts/slurm_cluster.sh stop [--dir DIR]   # stops, by PID, only the daemons `start` started
#
# The config lives in DIR (default /tmp/modsel-slurm), never in /etc/slurm, so
# every client command needs SLURM_CONF=DIR/slurm.conf (`env` prints it).
set -euo pipefail

usage() {
    sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'
    cat <<'EOF'

Options:
  --dir DIR            state folder: slurm.conf, logs, pid files (default /tmp/modsel-slurm)
  --ctld-port PORT     slurmctld port (default 6817)
  --slurmd-port PORT   slurmd port (default 6818)
  -h, --help           this help
EOF
}

die() { echo "error: $*" >&2; exit 2; }

command_name=${1:-}
[[ -z $command_name ]] && { usage >&2; exit 2; }
shift
case $command_name in
    -h|--help) usage; exit 0 ;;
    install|start|stop|status|env) ;;
    *) die "unknown command '$command_name' (choose from: install start stop status env)" ;;
esac

state_dir=${MODSEL_SLURM_DIR:-/tmp/modsel-slurm}
ctld_port=6817
slurmd_port=6818
while (($#)); do
    case $1 in
        --dir) [[ $# -ge 2 ]] || die "--dir needs a value"; state_dir=$2; shift 2 ;;
        --ctld-port) [[ $# -ge 2 ]] || die "--ctld-port needs a value"; ctld_port=$2; shift 2 ;;
        --slurmd-port) [[ $# -ge 2 ]] || die "--slurmd-port needs a value"; slurmd_port=$2; shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) die "unknown option '$1' (see --help)" ;;
    esac
done
[[ $state_dir == /* ]] || state_dir=$PWD/$state_dir
conf=$state_dir/slurm.conf
export SLURM_CONF=$conf

as_root() {
    if [[ $(id -u) -eq 0 ]]; then "$@"
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then sudo -n "$@"
    else die "this needs root (or passwordless sudo): $*"
    fi
}

pid_alive() { [[ -n ${1:-} ]] && kill -0 "$1" 2>/dev/null; }

munge_works() { command -v munge >/dev/null && munge -n 2>/dev/null | unmunge >/dev/null 2>&1; }

# Waits up to $1 seconds for the command "$2..." to succeed.
wait_for() {
    local seconds=$1; shift
    local deadline=$((SECONDS + seconds))
    until "$@"; do
        ((SECONDS < deadline)) || return 1
        sleep 0.2
    done
}

installed_version() {
    dpkg-query -W -f='${Version}' "$1" 2>/dev/null || echo "(version unknown)"
}

do_install() {
    if command -v sbatch >/dev/null && command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v munged >/dev/null; then
        # not `sbatch --version`: with SLURM_CONF exported and no cluster yet it retries for 60 s
        echo "slurm and munge are already installed (slurm-wlm $(installed_version slurm-wlm))"
        return
    fi
    command -v apt-get >/dev/null || die "apt-get not found: install slurm-wlm and munge with your package manager"
    as_root apt-get update -qq
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
    echo "installed slurm-wlm $(installed_version slurm-wlm) and munge $(installed_version munge)"
}

write_config() {
    command -v slurmd >/dev/null || die "slurmd not found: run '$0 install' first"
    # slurmd -C prints this machine's hardware line; RealMemory must stay below
    # the real value or the node is drained, so keep a 10% margin.
    local hardware node_name real_memory
    hardware=$(slurmd -C | head -1)
    node_name=$(sed -n 's/^NodeName=\([^ ]*\).*/\1/p' <<<"$hardware")
    real_memory=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$hardware")
    hardware=${hardware/RealMemory=$real_memory/RealMemory=$((real_memory * 9 / 10))}
    mkdir -p "$state_dir/spool" "$state_dir/state"
    cat >"$conf" <<EOF
# single-node cluster written by scripts/slurm_cluster.sh
ClusterName=modsel
SlurmctldHost=$node_name(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
# Without this, array tasks wait for the periodic scheduler pass (~3 s each).
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
ReturnToService=2
# Finished tasks stay visible to 'scontrol show job' this long (no slurmdbd here).
MinJobAge=600
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
StateSaveLocation=$state_dir/state
SlurmdSpoolDir=$state_dir/spool
SlurmctldPidFile=$state_dir/slurmctld.pid
SlurmdPidFile=$state_dir/slurmd.pid
SlurmctldLogFile=$state_dir/slurmctld.log
SlurmdLogFile=$state_dir/slurmd.log
$hardware NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=debug Nodes=$node_name Default=YES MaxTime=INFINITE State=UP
EOF
    echo "$node_name" >"$state_dir/node_name"
}

do_start() {
    if pid_alive "$(cat "$state_dir/slurmctld.pid" 2>/dev/null)"; then
        die "a cluster is already running from $state_dir (run '$0 stop --dir $state_dir' first)"
    fi
    mkdir -p "$state_dir"
    write_config
    rm -f "$state_dir/started_munged"
    if ! munge_works; then
        # munged refuses to run as root; it needs its own user and /run/munge.
        as_root install -d -o munge -g munge -m 0755 /run/munge
        as_root runuser -u munge -- /usr/sbin/munged
        wait_for 10 munge_works || die "munged did not start (see /var/log/munge/munged.log)"
        cat /run/munge/munged.pid >"$state_dir/started_munged"
    fi
    as_root env SLURM_CONF="$conf" slurmctld
    ctld_up() { scontrol ping >/dev/null 2>&1; }
    wait_for 20 ctld_up \
        || die "slurmctld did not come up (see $state_dir/slurmctld.log)"
    as_root env SLURM_CONF="$conf" slurmd -N "$(cat "$state_dir/node_name")"
    node_idle() { sinfo -h -N -o %t 2>/dev/null | grep -qE '^(idle|mix|alloc)'; }
    wait_for 30 node_idle || die "the node did not become idle (see $state_dir/slurmd.log, $state_dir/slurmctld.log)"
    echo "slurm cluster up: $(sinfo -h -o '%P %D nodes %c cpus %m MB %t')"
    echo "export SLURM_CONF=$conf"
}

# Sends SIGTERM to one daemon by the PID it recorded, then waits for it to exit.
stop_pid_file() {
    local name=$1 file=$2 pid
    pid=$(cat "$file" 2>/dev/null || true)
    if pid_alive "$pid"; then
        as_root kill "$pid"
        wait_for 15 bash -c "! kill -0 $pid 2>/dev/null" || as_root kill -9 "$pid"
        echo "stopped $name (pid $pid)"
    fi
    rm -f "$file"
}

do_stop() {
    stop_pid_file slurmd "$state_dir/slurmd.pid"
    stop_pid_file slurmctld "$state_dir/slurmctld.pid"
    # A munged that was already running before 'start' belongs to someone else.
    [[ -f $state_dir/started_munged ]] && stop_pid_file munged "$state_dir/started_munged"
    return 0
}

do_status() {
    local name pid
    for name in slurmctld slurmd; do
        pid=$(cat "$state_dir/$name.pid" 2>/dev/null || true)
        if pid_alive "$pid"; then echo "$name: running (pid $pid)"; else echo "$name: not running"; fi
    done
    if munge_works; then echo "munged: running"; else echo "munged: not running"; fi
    pid_alive "$(cat "$state_dir/slurmctld.pid" 2>/dev/null)" && sinfo
    return 0
}

case $command_name in
    install) do_install ;;
    start) do_start ;;
    stop) do_stop ;;
    status) do_status ;;
    env) echo "export SLURM_CONF=$conf" ;;
esac
