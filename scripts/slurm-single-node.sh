#!/usr/bin/env bash
# A real single-node Slurm cluster on this machine, for tests/test_slurm.py (run as root;
# .ci/run calls it). Debian 12's slurm-wlm and munge: munged as the munge user with a
# generated key, /etc/slurm/slurm.conf with one node of `nproc` CPUs, slurmctld and
# slurmd started, then it waits until `sinfo` shows the node idle. Idempotent: run it
# again and it keeps running daemons, restarting them only if the configuration changed.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive

[ "$(id -u)" = 0 ] || { echo "slurm-single-node.sh: must run as root" >&2; exit 1; }
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null ||
        ! command -v munged >/dev/null; then
    apt-get update -qq
    apt-get install -y -qq slurm-wlm munge >/dev/null
fi

# -- munge: a key of its own (owned by munge, 0400), the daemon as the munge user
install -d -o munge -g munge -m 0700 /etc/munge /var/lib/munge /var/log/munge
install -d -o munge -g munge -m 0755 /run/munge
if [ ! -s /etc/munge/munge.key ]; then
    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile=/etc/munge/munge.key --force
    else
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
    fi
fi
chown munge:munge /etc/munge/munge.key
chmod 0400 /etc/munge/munge.key
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    rm -f /run/munge/munged.pid
    runuser -u munge -- /usr/sbin/munged
    for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
    munge -n | unmunge >/dev/null || { echo "munged does not answer" >&2; exit 1; }
fi

# -- slurm.conf (where Debian's slurm-wlm reads it)
node=$(hostname -s)
cpus=$(nproc)
install -d -m 0755 /etc/slurm /var/log/slurm
install -d -m 0700 /var/spool/slurmctld /var/spool/slurmd
conf=$(cat <<EOF
# written by scripts/slurm-single-node.sh: one node, this machine
ClusterName=wetdem
SlurmctldHost=${node}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
KillWait=30
MinJobAge=600
InactiveLimit=0
SlurmdTimeout=300
NodeName=${node} NodeAddr=127.0.0.1 CPUs=${cpus} State=UNKNOWN
PartitionName=debug Nodes=${node} Default=YES MaxTime=INFINITE State=UP
EOF
)
changed=0
if [ "$(cat /etc/slurm/slurm.conf 2>/dev/null)" != "$conf" ]; then
    printf '%s\n' "$conf" > /etc/slurm/slurm.conf.tmp
    chmod 0644 /etc/slurm/slurm.conf.tmp
    mv /etc/slurm/slurm.conf.tmp /etc/slurm/slurm.conf
    changed=1
fi

# -- the daemons: kept if running on this configuration, else (re)started
running() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
stop() {
    if running "$1"; then
        local pid
        pid=$(cat "$1")
        kill "$pid"
        for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
    rm -f "$1"
}
if [ "$changed" = 1 ]; then
    stop /run/slurmd.pid
    stop /run/slurmctld.pid
fi
running /run/slurmctld.pid || slurmctld
for _ in $(seq 100); do scontrol ping >/dev/null 2>&1 && break; sleep 0.2; done
running /run/slurmd.pid || slurmd

# -- wait for the node to be idle (a node left down by an earlier run is resumed)
state=""
for i in $(seq 150); do
    state=$(sinfo -h -n "$node" -o '%T' 2>/dev/null | head -n 1)
    case "$state" in
        idle|mixed|allocated) break ;;
        down*|drain*|fail*) [ $((i % 10)) = 1 ] &&
            scontrol update NodeName="$node" State=RESUME 2>/dev/null || true ;;
    esac
    sleep 0.2
done
case "$state" in
    idle|mixed|allocated) ;;
    *) echo "slurm-single-node.sh: node $node is '${state:-unknown}', not idle" >&2
       tail -n 20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log >&2 || true
       exit 1 ;;
esac
echo "slurm: node $node ($cpus CPUs) $state, partition debug"
