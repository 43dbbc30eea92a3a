#!/usr/bin/env bash
# A throwaway single-node SLURM cluster, for testing the submitit_slurm launcher on one machine.
#
#   eval "$(scripts/slurm_cluster.sh start [DIR])"   # prints: export SLURM_CONF=DIR/slurm.conf
#   selfdev-run -m seed=0,1,2 steps=60 hydra/launcher=submitit_slurm hydra.launcher.partition=debug
#   scripts/slurm_cluster.sh stop [DIR]              # DIR: the folder of $SLURM_CONF by default
#
# Everything lives in DIR (a new temporary folder by default): munge's key and socket, slurm.conf,
# the state, spool and log folders, and `pids`, the daemons it started (munged, slurmctld, slurmd).
# `stop` cancels the cluster's jobs and ends those daemons only. Both are idempotent. Needs root
# and Debian's packages slurm-wlm and munge (apt-get install slurm-wlm munge).
# SLURM_CLUSTER_TIMEOUT (seconds, default 60) bounds each wait.
set -Eeuo pipefail

TIMEOUT=${SLURM_CLUSTER_TIMEOUT:-60}
PARTITION=debug
NODE=$(hostname -s)

die() {
  echo "slurm_cluster.sh: error: $*" >&2
  exit 1
}

# is the daemon of pid $1 still the one started for folder $2 (not another process reusing the pid)?
ours() {
  [ -r "/proc/$1/cmdline" ] && tr '\0' ' ' <"/proc/$1/cmdline" | grep -qF -- "$2/"
}

running() {
  local dir=$1 name pid
  [ -f "$dir/pids" ] || return 1
  while read -r name pid; do
    ours "$pid" "$dir" || return 1
  done <"$dir/pids"
}

# wait_for SECONDS WHAT COMMAND...: runs COMMAND each 0.5 s until it succeeds, or fails naming WHAT
wait_for() {
  local seconds=$1 what=$2 deadline
  shift 2
  deadline=$((SECONDS + seconds))
  until "$@" >/dev/null 2>&1; do
    [ "$SECONDS" -lt "$deadline" ] || return 1
    sleep 0.5
  done
  echo "$what" >&2
}

# two free TCP ports (bound at once, so distinct), for slurmctld and slurmd: clusters can run side by side
free_ports() {
  python3 -c 'import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*(x.getsockname()[1] for x in s))'
}

write_config() {
  local dir=$1 cpus memory ctld_port slurmd_port
  cpus=$(nproc)
  read -r ctld_port slurmd_port < <(free_ports)
  memory=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)  # MB; slurmd drains a node that has less
  mkdir -p "$dir"/{munge,state,spool,log}
  chmod 755 "$dir" "$dir/munge"  # munged wants its socket's folder searchable
  [ -f "$dir/munge/munge.key" ] || mungekey --create --keyfile="$dir/munge/munge.key"
  cat >"$dir/slurm.conf" <<EOF
# written by scripts/slurm_cluster.sh: one node, one partition, no accounting
ClusterName=selfdev
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
ReturnToService=2
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=$PARTITION Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

# launch DIR NAME COMMAND...: starts a daemon (in the foreground, logging to stderr) in the
# background, into log/NAME.log, and records its pid
launch() {
  local dir=$1 name=$2
  shift 2
  nohup "$@" >>"$dir/log/$name.log" 2>&1 </dev/null &
  echo "$name $!" >>"$dir/pids"
}

munge_works() {
  munge -n --socket="$1/munge/munge.socket" | unmunge --socket="$1/munge/munge.socket"
}

node_idle() {
  [ "$(sinfo -h -n "$NODE" -o %T 2>/dev/null)" = idle ]
}

no_jobs() {
  [ -z "$(squeue -h -o %i)" ]
}

start() {
  local dir=${1:-}
  for program in munged mungekey unmunge slurmctld slurmd sinfo sbatch python3; do
    command -v "$program" >/dev/null || die "$program not found (slurm-wlm, munge, python3): apt-get install slurm-wlm munge"
  done
  [ "$(id -u)" -eq 0 ] || die "the cluster's daemons run as root: run this as root"
  [ -n "$dir" ] || dir=$(mktemp -d "${TMPDIR:-/tmp}/selfdev-slurm.XXXXXX")
  dir=$(realpath -m "$dir")
  export SLURM_CONF=$dir/slurm.conf
  if running "$dir"; then
    echo "cluster already running in $dir" >&2
  else
    [ ! -f "$dir/pids" ] || stop "$dir"  # what is left of a cluster that died
    write_config "$dir"
    trap 'stop "$dir" >/dev/null 2>&1' ERR
    launch "$dir" munged munged --foreground --force --key-file="$dir/munge/munge.key" \
      --socket="$dir/munge/munge.socket" --pid-file="$dir/munge/munged.pid" \
      --seed-file="$dir/munge/munged.seed" --log-file="$dir/log/munged.log"
    wait_for "$TIMEOUT" "munge: credentials encode and decode" \
      munge_works "$dir" ||
      fail "$dir" "munged: no credential (munge -n | unmunge) after ${TIMEOUT}s" "$dir/log/munged.log"
    launch "$dir" slurmctld slurmctld -D -f "$SLURM_CONF"
    wait_for "$TIMEOUT" "slurmctld: answers" scontrol ping ||
      fail "$dir" "slurmctld: no answer (scontrol ping) after ${TIMEOUT}s" "$dir/log/slurmctld.log"
    launch "$dir" slurmd slurmd -D -f "$SLURM_CONF"
    trap - ERR
  fi
  wait_for "$TIMEOUT" "node $NODE: idle in partition $PARTITION" node_idle ||
    fail "$dir" "node $NODE not idle after ${TIMEOUT}s (sinfo: $(sinfo -h -o '%T %E' 2>&1))" "$dir/log/slurmd.log"
  echo "export SLURM_CONF=$SLURM_CONF"
}

# fail DIR MESSAGE LOG: ends what start began; the one-line error, then the end of the daemon's log
fail() {
  stop "$1" >/dev/null 2>&1 || true
  echo "slurm_cluster.sh: error: $2; the end of $3:" >&2
  tail -n 20 "$3" | sed 's/^/  /' >&2
  exit 1
}

stop() {
  local dir=${1:-} name pid deadline
  if [ -z "$dir" ]; then
    [ -n "${SLURM_CONF:-}" ] || die "stop: give the cluster's folder, or set SLURM_CONF to its slurm.conf"
    dir=$(dirname "$SLURM_CONF")
  fi
  dir=$(realpath -m "$dir")
  [ -f "$dir/pids" ] || {
    echo "no cluster in $dir: nothing to stop" >&2
    return 0
  }
  if running "$dir"; then  # its jobs first: slurmd's job steps outlive slurmd
    export SLURM_CONF=$dir/slurm.conf
    scancel --full --partition="$PARTITION" >/dev/null 2>&1 || true
    wait_for "$TIMEOUT" "jobs: none left" no_jobs ||
      echo "slurm_cluster.sh: warning: jobs still queued after ${TIMEOUT}s: $(squeue -h -o %i | tr '\n' ' ')" >&2
  fi
  tac "$dir/pids" | while read -r name pid; do
    ours "$pid" "$dir" || continue
    kill -TERM "$pid"
    deadline=$((SECONDS + TIMEOUT))
    while ours "$pid" "$dir" && [ "$SECONDS" -lt "$deadline" ]; do sleep 0.2; done
    if ours "$pid" "$dir"; then
      echo "slurm_cluster.sh: warning: $name ($pid) still running after ${TIMEOUT}s: killed" >&2
      kill -KILL "$pid"
    fi
    echo "$name ($pid): stopped" >&2
  done
  rm "$dir/pids"
}

case "${1:-}" in
  start) start "${2:-}" ;;
  stop) stop "${2:-}" ;;
  *)
    echo "usage: $0 start [DIR] | stop [DIR]" >&2
    exit 2
    ;;
esac
