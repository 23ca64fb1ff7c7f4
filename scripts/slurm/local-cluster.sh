#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, from Debian's slurm-wlm
# (slurmctld, slurmd, slurm-client) and munge packages, for the tests and
# for trying the job arrays without a cluster.
#
#   scripts/slurm/local-cluster.sh start [DIR]   # default DIR: /tmp/oanbv-slurm
#   scripts/slurm/local-cluster.sh stop  [DIR]
#   scripts/slurm/local-cluster.sh env   [DIR]   # prints `export SLURM_CONF=...`
#
# Everything lives in DIR: munge key and socket, slurm.conf, state, spool,
# logs, pid files. Nothing under /etc is changed. The node is this host with
# its CPUs and memory; the ports are 16817/16818 (slurmctld/slurmd), away
# from a system Slurm's 6817/6818. Must run as root (slurmd starts jobs as
# the submitting user); `start` waits until the node is idle.
set -euo pipefail
CMD="${1:-}"
DIR="${2:-/tmp/oanbv-slurm}"
CONF="$DIR/slurm.conf"

need() { command -v "$1" >/dev/null 2>&1 || { echo "local-cluster: $1 not found (Debian packages slurmctld slurmd slurm-client munge; scripts/setup.sh installs them)" >&2; exit 1; }; }

stop() {
  for p in slurmd slurmctld munged; do
    local f="$DIR/$p.pid"
    if [[ -f "$f" ]]; then kill "$(cat "$f")" 2>/dev/null || true; fi
  done
  for _ in $(seq 1 50); do
    local alive=0
    for p in slurmd slurmctld munged; do
      [[ -f "$DIR/$p.pid" ]] && kill -0 "$(cat "$DIR/$p.pid")" 2>/dev/null && alive=1
    done
    ((alive)) || break
    sleep 0.1
  done
  rm -f "$DIR"/*.pid
}

case "$CMD" in
  start)
    for t in munged slurmctld slurmd sbatch sinfo; do need "$t"; done
    if [[ "$(id -u)" != 0 ]]; then echo "local-cluster: start needs root" >&2; exit 1; fi
    stop
    for port in 16817 16818; do
      if (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
        echo "local-cluster: port $port is in use (another local cluster? stop it with: $0 stop ITS_DIR)" >&2
        exit 1
      fi
    done
    mkdir -p "$DIR"/{state,spool,log,munge}
    chmod 700 "$DIR/munge"
    [[ -f "$DIR/munge/munge.key" ]] || dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none
    chmod 400 "$DIR/munge/munge.key"
    munged --force --key-file="$DIR/munge/munge.key" --socket="$DIR/munge/munge.socket" \
      --pid-file="$DIR/munged.pid" --log-file="$DIR/log/munged.log" --seed-file="$DIR/munge/seed"
    HOST="$(hostname -s)"
    CPUS="$(nproc)"
    MEM_MB="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
    cat > "$CONF" <<CONF
ClusterName=oanbv-local
SlurmctldHost=$HOST
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket=$DIR/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=1
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
ReturnToService=2
SchedulerType=sched/backfill
SlurmdTimeout=60
InactiveLimit=0
MinJobAge=600
KillWait=5
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=local Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
    export SLURM_CONF="$CONF"
    slurmctld -f "$CONF"
    slurmd -f "$CONF"
    for _ in $(seq 1 100); do
      if sinfo -h -o %T 2>/dev/null | grep -qx idle; then
        echo "local-cluster: up ($HOST, $CPUS CPUs, $MEM_MB MB); export SLURM_CONF=$CONF"
        exit 0
      fi
      sleep 0.2
    done
    echo "local-cluster: the node did not become idle; logs in $DIR/log" >&2
    sinfo >&2 || true
    tail -n 20 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 || true
    exit 1
    ;;
  stop)
    stop
    echo "local-cluster: stopped"
    ;;
  env)
    echo "export SLURM_CONF=$CONF"
    ;;
  *)
    echo "usage: $0 start|stop|env [DIR]" >&2
    exit 2
    ;;
esac
