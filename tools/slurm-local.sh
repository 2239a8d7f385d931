#!/usr/bin/env bash
# A single-node SLURM cluster on this machine, with accounting, to try `--profile profiles/slurm`
# without a real cluster:  tools/slurm-local.sh up | down | status
#
#   up      install what is missing (apt-get, as root: slurm-wlm slurmdbd munge mariadb-server),
#           write the configs (/etc/slurm/slurm.conf, slurmdbd.conf: one node = this host with
#           2 CPUs, partition `main`, cluster `marinesnow`, account `marinesnow`), start munged,
#           MariaDB, slurmdbd, slurmctld and slurmd, then submit one job and find it in sacct.
#           Idempotent: what already runs is left running.
#   down    stop every daemon that `up` started (and nothing else), in reverse order.
#   status  one line per daemon and the partition; exit 0 only when all is up.
#
# Everything listens on this machine only (SLURM on 127.0.0.1, MariaDB on its Unix socket).
# Every wait is bounded; a failure ends with one line `slurm-local: error: ...`, exit 1.
# Not for a machine that already has its own SLURM: configs not written by this script are
# left alone (and `up` refuses).
set -euo pipefail

STATE=${SLURM_LOCAL_STATE:-/var/lib/marinesnow-slurm}
ETC=/etc/slurm
MARK="# written by marinesnow tools/slurm-local.sh"
CLUSTER=marinesnow
ACCOUNT=marinesnow
PARTITION=main
CPUS=2
NODE=$(hostname -s)
DB_SOCK=/run/mysqld/mysqld.sock
WAIT_S=${SLURM_LOCAL_WAIT_S:-60}

die() { echo "slurm-local: error: $*" >&2; exit 1; }
say() { echo "slurm-local: $*"; }

# wait_for SECONDS WHAT CMD...: run CMD every half second until it succeeds; die after SECONDS
# (CMD bounds itself: the SLURM clients below run under `timeout`).
wait_for() {
  local limit=$1 what=$2 t0=$SECONDS
  shift 2
  until "$@" >/dev/null 2>&1; do
    (( SECONDS - t0 < limit )) || die "$what not ready after ${limit} s$(last_fatal)"
    sleep 0.5
  done
}

# the newest fatal line of a daemon's log, if any (what to print beside a timeout)
last_fatal() {
  local line
  line=$(grep -h "fatal" "$STATE"/log/*.log 2>/dev/null | tail -1)
  if [ -n "$line" ]; then echo ": $line"; else echo " (logs: $STATE/log/)"; fi
}

alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

install_missing() {
  local missing=()
  command -v sbatch >/dev/null || missing+=(slurm-wlm)
  [ -x /usr/sbin/slurmdbd ] || missing+=(slurmdbd)
  [ -x /usr/sbin/munged ] || missing+=(munge)
  [ -x /usr/sbin/mariadbd ] || missing+=(mariadb-server)
  [ ${#missing[@]} = 0 ] && return
  [ "$(id -u)" = 0 ] || die "not root: cannot install ${missing[*]} (sudo apt-get install -y ${missing[*]})"
  command -v apt-get >/dev/null || die "no apt-get: install ${missing[*]} yourself"
  say "installing ${missing[*]} with apt-get"
  export DEBIAN_FRONTEND=noninteractive
  timeout 300 apt-get update -qq || die "apt-get update failed"
  timeout 600 apt-get install -y -qq "${missing[@]}" >/dev/null || die "apt-get install ${missing[*]} failed"
}

# write_conf FILE MODE: stdin to FILE unless FILE exists without our mark.
write_conf() {
  if [ -e "$1" ] && ! grep -qF "$MARK" "$1"; then
    die "$1 exists and was not written by this script: not touching a real cluster's config"
  fi
  { echo "$MARK"; cat; } > "$1.tmp"
  chmod "$2" "$1.tmp"
  if cmp -s "$1.tmp" "$1"; then rm "$1.tmp"; else mv "$1.tmp" "$1"; CHANGED="$CHANGED $1"; fi
}
CHANGED=
RUNNING=

write_configs() {
  local mem
  mem=$(slurmd -C | sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p')
  [ -n "$mem" ] || die "slurmd -C reported no RealMemory"
  mkdir -p "$ETC" "$STATE"/{log,ctld,spool,run}
  write_conf "$ETC/slurm.conf" 644 <<EOF
ClusterName=$CLUSTER
SlurmctldHost=$NODE(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/run/slurmctld.pid
SlurmdPidFile=$STATE/run/slurmd.pid
SlurmctldLogFile=$STATE/log/slurmctld.log
SlurmdLogFile=$STATE/log/slurmd.log
# no cgroups (containers): processes tracked by their parent, no CPU binding
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
# a job that asks for more than the partition has is refused at sbatch, not left pending forever
EnforcePartLimits=ALL
# accounting in MariaDB through slurmdbd: sacct (how the Snakemake plugin follows its jobs)
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=127.0.0.1
AccountingStorageEnforce=associations
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=5
JobCompType=jobcomp/none
# keep sbatch --comment (the Snakemake plugin's rule_NAME_wildcards_...) for sacct -o Comment
AccountingStoreFlags=job_comment
# quick turnover for short test jobs
MinJobAge=30
KillWait=5
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=$mem State=UNKNOWN
PartitionName=$PARTITION Nodes=$NODE Default=YES MaxTime=INFINITE MaxCPUsPerNode=$CPUS State=UP
EOF
  write_conf "$ETC/slurmdbd.conf" 600 <<EOF
AuthType=auth/munge
DbdHost=$NODE
DbdAddr=127.0.0.1
SlurmUser=root
PidFile=$STATE/run/slurmdbd.pid
LogFile=$STATE/log/slurmdbd.log
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageLoc=slurm_acct_db
StorageUser=slurm
StoragePass=slurm-local
EOF
}

start_munge() {
  if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then return; fi
  [ -s /etc/munge/munge.key ] || { mungekey -c -f -k /etc/munge/munge.key; chown munge: /etc/munge/munge.key; }
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge: /run/munge /var/log/munge /var/lib/munge
  say "starting munged"
  runuser -u munge -- /usr/sbin/munged || die "munged did not start (see /var/log/munge/munged.log)"
  wait_for "$WAIT_S" munged sh -c 'munge -n </dev/null | timeout 10 unmunge'
  cp /run/munge/munged.pid "$STATE/run/munged.started"
}

db() { mariadb --socket="$DB_SOCK" -u root "$@"; }

start_mariadb() {
  if ! timeout 10 mariadb-admin --socket="$DB_SOCK" ping >/dev/null 2>&1; then
    mkdir -p /run/mysqld "$STATE/mariadb" && chown mysql: /run/mysqld "$STATE/mariadb"
    say "starting MariaDB (Unix socket only)"
    setsid /usr/sbin/mariadbd --user=mysql --skip-networking --socket="$DB_SOCK" \
      --pid-file="$STATE/mariadb/mariadb.pid" --log-error="$STATE/mariadb/mariadb.log" </dev/null >/dev/null 2>&1 &
    wait_for "$WAIT_S" "MariaDB (log: $STATE/mariadb/mariadb.log)" timeout 10 mariadb-admin --socket="$DB_SOCK" ping
    cp "$STATE/mariadb/mariadb.pid" "$STATE/run/mariadb.started"
  fi
  db -e "CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY 'slurm-local';
         GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';" || die "cannot create the slurm database user"
}

# start NAME PIDFILE CMD...: a SLURM daemon (they daemonize themselves and write PIDFILE).
start() {
  local name=$1 pid=$2
  shift 2
  if alive "$pid"; then RUNNING="$RUNNING $name"; return; fi
  say "starting $name"
  rm -f "$STATE/log/$name.log"  # so that a fatal line in it is this start's
  "$@" || die "$name did not start (see $STATE/log/$name.log)"
  wait_for "$WAIT_S" "$name" alive "$pid"
  cp "$pid" "$STATE/run/$name.started"
}

has_assoc() { [ -n "$(timeout 15 sacctmgr -n -P list "$@" 2>/dev/null)" ]; }

accounts() {
  wait_for "$WAIT_S" slurmdbd timeout 10 sacctmgr -n list cluster
  has_assoc cluster "$CLUSTER" || timeout 15 sacctmgr -i add cluster "$CLUSTER" >/dev/null
  has_assoc account "$ACCOUNT" || timeout 15 sacctmgr -i add account "$ACCOUNT" Cluster="$CLUSTER" \
    Description="marinesnow test cluster" Organization=marinesnow >/dev/null
  has_assoc assoc user=root account="$ACCOUNT" || timeout 15 sacctmgr -i add user root Account="$ACCOUNT" >/dev/null
  timeout 15 sacctmgr -i modify user root set DefaultAccount="$ACCOUNT" >/dev/null 2>&1 || true  # "nothing modified" when it is
}

node_ready() { timeout 10 sinfo -h -n "$NODE" -o %T | grep -Eq '^(idle|mixed|allocated|completing)'; }

smoke_job() {
  # one job through sbatch, found in sacct: proves submission, the node and accounting
  local id
  id=$(timeout 30 sbatch --parsable -p "$PARTITION" -A "$ACCOUNT" -t 1 -c 1 --mem=10 -J slurm-local-check -o /dev/null --wrap true) \
    || die "sbatch failed"
  wait_for "$WAIT_S" "job $id in sacct" sh -c "timeout 10 sacct -n -X -j $id -o State | grep -q COMPLETED"
}

up() {
  install_missing
  write_configs
  start_munge
  start_mariadb
  start slurmdbd "$STATE/run/slurmdbd.pid" /usr/sbin/slurmdbd
  accounts
  start slurmctld "$STATE/run/slurmctld.pid" /usr/sbin/slurmctld
  wait_for "$WAIT_S" slurmctld sh -c 'timeout 10 scontrol ping | grep -q UP'
  start slurmd "$STATE/run/slurmd.pid" /usr/sbin/slurmd
  # daemons that were already running must read a changed config
  if [[ $CHANGED == *slurmdbd.conf* && $RUNNING == *slurmdbd* ]]; then
    die "slurmdbd.conf changed while slurmdbd runs: $0 down, then $0 up"
  fi
  if [[ $CHANGED == *slurm.conf* && $RUNNING == *slurmctld* ]]; then
    say "slurm.conf changed: scontrol reconfigure"
    timeout 30 scontrol reconfigure >/dev/null || die "scontrol reconfigure failed"
  fi
  wait_for "$WAIT_S" "node $NODE" sh -c "timeout 10 sinfo -h -n $NODE -o %T | grep -Eqv '^(unknown|not_responding)'"
  if ! node_ready; then  # e.g. down after an unclean stop: it is ours, bring it back
    timeout 10 scontrol update NodeName="$NODE" State=RESUME >/dev/null 2>&1 || true
    wait_for "$WAIT_S" "node $NODE (state $(timeout 10 sinfo -h -n "$NODE" -o %T))" node_ready
  fi
  smoke_job
  say "up: cluster $CLUSTER, partition $PARTITION ($NODE, $CPUS CPUs), account $ACCOUNT; stop with: $0 down"
}

down() {
  local name pid t0
  for name in slurmd slurmctld slurmdbd mariadb munged; do
    [ -s "$STATE/run/$name.started" ] || continue
    pid=$(cat "$STATE/run/$name.started")
    if kill -0 "$pid" 2>/dev/null; then
      say "stopping $name ($pid)"
      kill "$pid"
      t0=$SECONDS
      while kill -0 "$pid" 2>/dev/null && (( SECONDS - t0 < 30 )); do sleep 0.5; done
      kill -0 "$pid" 2>/dev/null && { say "$name did not stop in 30 s: killing it"; kill -9 "$pid" || true; }
    fi
    rm -f "$STATE/run/$name.started"
  done
}

status() {
  local ok=0 name pid
  for name in munged mariadb slurmdbd slurmctld slurmd; do
    case $name in
      munged) pid=/run/munge/munged.pid ;;
      mariadb) pid=$STATE/mariadb/mariadb.pid ;;
      *) pid=$STATE/run/$name.pid ;;
    esac
    if alive "$pid"; then echo "$name: running ($(cat "$pid"))"; else echo "$name: not running"; ok=1; fi
  done
  if ! command -v sbatch >/dev/null; then
    echo "sbatch: not on PATH (install slurm-wlm: $0 up)"; ok=1
  elif ! timeout 10 sinfo -h -p "$PARTITION" -o "%P" 2>/dev/null | grep -q .; then
    echo "partition $PARTITION: missing (is slurmctld up? $0 up)"; ok=1
  else
    echo "partition: $(timeout 10 sinfo -h -p "$PARTITION" -o '%P %a nodes=%D %T')"
  fi
  return $ok
}

case ${1:-} in
  up) up ;;
  down) down ;;
  status) status ;;
  *) echo "usage: $0 up|down|status" >&2; exit 2 ;;
esac
