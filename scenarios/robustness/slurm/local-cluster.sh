#!/bin/bash
# A single-node Slurm cluster on this machine, for the `slurm` stage of `cargo xtask test` and
# for trying the robustness study's job array without a cluster: installs Debian's slurm-wlm and
# munge (apt-get, only when missing), writes /etc/slurm/slurm.conf for one node `localhost`
# (127.0.0.1, every CPU of this machine; proctrack/linuxproc and task/none, so no cgroups are
# needed, as in a container), and starts munged, slurmctld and slurmd when they are not running.
# Idempotent: a second run changes nothing and returns at once. Run as root (it installs
# packages and starts daemons). On a real cluster none of this is needed: the site's Slurm runs
# the same array.sbatch and submit.sh (docs/robustness.md).
#   sudo bash scenarios/robustness/slurm/local-cluster.sh        # set up and start
#   bash scenarios/robustness/slurm/local-cluster.sh --stop      # stop the three daemons
set -euo pipefail

CONF_DIR=/etc/slurm
CONF="$CONF_DIR/slurm.conf"
LOG_DIR=/var/log/slurm
MARK="# written by hydraulic-arm-control scenarios/robustness/slurm/local-cluster.sh"

say() { echo "local-cluster: $*"; }
fail() { echo "local-cluster: $*" >&2; exit 1; }

stop() {
    for d in slurmd slurmctld munged; do
        for f in "/run/$d.pid" "/run/munge/$d.pid"; do
            if [ -s "$f" ] && kill -0 "$(cat "$f")" 2>/dev/null; then
                kill "$(cat "$f")" && say "stopped $d"
            fi
        done
    done
}
if [ "${1:-}" = "--stop" ]; then stop; exit 0; fi

[ "$(id -u)" = 0 ] || fail "run as root (it installs slurm-wlm and munge and starts their daemons)"

# 1. Packages.
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    say "installing slurm-wlm and munge with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi

# 2. The munge key (the package makes one on most systems; a container may have none).
if [ ! -s /etc/munge/munge.key ]; then
    say "creating /etc/munge/munge.key"
    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile=/etc/munge/munge.key
    else
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    fi
fi
chown munge:munge /etc/munge/munge.key
chmod 400 /etc/munge/munge.key
mkdir -p /run/munge /var/lib/munge /var/log/munge
chown munge:munge /run/munge /var/lib/munge /var/log/munge /etc/munge
chmod 755 /run/munge

# 3. slurm.conf: one node, every CPU, no cgroups, no accounting. Rewritten only when it differs
# (a running slurmctld then restarts with it below).
cpus=$(nproc)
mkdir -p "$CONF_DIR" "$LOG_DIR" /var/spool/slurmctld /var/spool/slurmd
wanted=$(cat <<CONF
$MARK
ClusterName=local
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
# A job whose dependency can never be met (an array task failed) is cancelled, not left pending.
DependencyParameters=kill_invalid_depend
MinJobAge=600
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$LOG_DIR/slurmctld.log
SlurmdLogFile=$LOG_DIR/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=local Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
)
changed=0
if [ ! -f "$CONF" ] || [ "$(cat "$CONF")" != "$wanted" ]; then
    if [ -f "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
        fail "$CONF exists and was not written by this script: not touching a site's configuration"
    fi
    printf '%s\n' "$wanted" > "$CONF"
    changed=1
    say "wrote $CONF ($cpus CPUs)"
fi

running() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

# 4. Daemons.
if ! running /run/munge/munged.pid; then
    say "starting munged"
    runuser -u munge -- /usr/sbin/munged
fi
if [ "$changed" = 1 ]; then
    running /run/slurmd.pid && kill "$(cat /run/slurmd.pid)" || true
    running /run/slurmctld.pid && kill "$(cat /run/slurmctld.pid)" || true
    sleep 1
fi
if ! running /run/slurmctld.pid; then
    say "starting slurmctld"
    slurmctld
fi
if ! running /run/slurmd.pid; then
    say "starting slurmd"
    slurmd -N localhost
fi

# 5. Ready: the controller answers and the node is idle (or mixed/allocated by earlier jobs).
for _ in $(seq 1 60); do
    state=$(sinfo -h -n localhost -o '%T' 2>/dev/null || true)
    case "$state" in
        idle* | mixed* | allocated* | completing*) say "ready: node localhost $state, $cpus CPUs"; exit 0 ;;
        down* | drain*) scontrol update nodename=localhost state=resume 2>/dev/null || true ;;
    esac
    sleep 1
done
tail -n 5 "$LOG_DIR/slurmctld.log" "$LOG_DIR/slurmd.log" >&2 || true
fail "the node did not come up (state '${state:-none}'; logs in $LOG_DIR)"
