#!/usr/bin/env bash
# cluster.sh — a throwaway single-node Slurm cluster on localhost, for tests.
#
#   cluster.sh start DIR   write DIR/slurm.conf, start munged (if not running),
#                          slurmctld and slurmd, wait until the node is idle;
#                          prints `export SLURM_CONF=DIR/slurm.conf`
#   cluster.sh stop DIR    stop the daemons started by `start DIR`
#   cluster.sh logs DIR    print the daemons' logs (for failure reports)
#
# Needs root or password-less sudo (the daemons run as root) and
# Debian's slurm-wlm + munge. Settings that work in containers without
# systemd (NOTES.md): proctrack/linuxproc, task/none, no accounting,
# select/cons_tres with DefMemPerCPU (else one array task takes the node).
set -euo pipefail

die() { echo "cluster.sh: $*" >&2; exit 1; }

# The daemons run as root (SlurmUser=root; slurmd starts jobs as their
# submitter): directly when we are root, else through password-less sudo.
if [ "$(id -u)" = 0 ]; then SUDO=(); else SUDO=(sudo -n); fi
as_root() { "${SUDO[@]}" "$@"; }

logs() {
  local d=$1
  for f in "$d"/munged.log "$d"/slurmctld.log "$d"/slurmd.log; do
    [ -f "$f" ] || continue
    echo "---- $f (last 40 lines)" >&2
    tail -n 40 "$f" >&2
  done
}

free_port() { # a TCP port nobody listens on, from a pid-derived start
  local p=$(( 20000 + ($$ * 7 + $1) % 20000 ))
  while (echo >/dev/tcp/127.0.0.1/$p) 2>/dev/null; do p=$((p + 1)); done
  echo $p
}

start_munge() {
  local d=$1
  if munge -n </dev/null >/dev/null 2>&1 && unmunge </dev/null >/dev/null 2>&1 <<<"$(munge -n)"; then
    return 0 # a working munged is already there
  fi
  [ -s /etc/munge/munge.key ] || die "no /etc/munge/munge.key (is the munge package installed?)"
  as_root install -d -o munge -g munge -m 0755 /run/munge
  as_root install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
  as_root install -o munge -g munge -m 0644 /dev/null "$d/munged.log"
  as_root runuser -u munge -- /usr/sbin/munged --force --log-file="$d/munged.log" \
    || { logs "$d"; die "munged did not start"; }
  for _ in $(seq 50); do
    munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && return 0
    sleep 0.1
  done
  logs "$d"; die "munged started but does not answer"
}

start() {
  local d; d=$(mkdir -p "$1" && cd "$1" && pwd)
  [ "$(id -u)" = 0 ] || sudo -n true 2>/dev/null ||
    die "needs root or password-less sudo (set LAMINA_SKIP_SLURM=1 to skip the Slurm test)"
  for b in slurmctld slurmd sinfo sbatch munged; do
    command -v "$b" >/dev/null || [ -x "/usr/sbin/$b" ] || die "$b not found: apt-get install slurm-wlm munge"
  done
  mkdir -p "$d/state" "$d/spool"
  local host cpus mem
  host=$(hostname -s)
  cpus=$(nproc)
  mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 8 / 10 ))
  cat >"$d/slurm.conf" <<CONF
ClusterName=laminatest
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$(free_port 0)
SlurmdPort=$(free_port 1)
AuthType=auth/munge
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=1000
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
StateSaveLocation=$d/state
SlurmdSpoolDir=$d/spool
SlurmctldPidFile=$d/slurmctld.pid
SlurmdPidFile=$d/slurmd.pid
SlurmctldLogFile=$d/slurmctld.log
SlurmdLogFile=$d/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
MaxArraySize=1001
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
  export SLURM_CONF=$d/slurm.conf
  start_munge "$d"
  as_root /usr/sbin/slurmctld -i -f "$SLURM_CONF" || { logs "$d"; die "slurmctld did not start"; }
  as_root /usr/sbin/slurmd -f "$SLURM_CONF" -N "$host" || { logs "$d"; die "slurmd did not start"; }
  for _ in $(seq 150); do
    if sinfo -h -o '%T' 2>/dev/null | grep -qx 'idle'; then
      echo "export SLURM_CONF=$SLURM_CONF"
      return 0
    fi
    sleep 0.2
  done
  sinfo >&2 || true
  logs "$d"; stop "$d"
  die "the node did not become idle within 30 s"
}

stop() {
  local d=$1 pid
  for f in slurmd slurmctld; do
    [ -f "$d/$f.pid" ] || continue
    pid=$(cat "$d/$f.pid")
    as_root kill "$pid" 2>/dev/null || true
    for _ in $(seq 50); do as_root kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    as_root kill -9 "$pid" 2>/dev/null || true
    as_root rm -f "$d/$f.pid"
  done
}

case "${1:-}" in
  start) start "${2:?DIR}" ;;
  stop) stop "${2:?DIR}" ;;
  logs) logs "${2:?DIR}" ;;
  *) echo "usage: $0 start|stop|logs DIR" >&2; exit 1 ;;
esac
