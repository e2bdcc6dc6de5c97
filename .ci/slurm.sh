#!/usr/bin/env bash
# A single-node Slurm cluster on localhost (Debian 12: munge + slurmctld + slurmd, no
# systemd) for the sweep tests. Source it, then call `slurm_start`; `slurm_stop` stops
# exactly the three daemons `slurm_start` started (by pid). Must run as root.
# The recipe and its settings: docs/decisions.md#slurm-in-ci.

SLURM_RUN=""
MUNGE_PID=""; CTLD_PID=""; SLURMD_PID=""

slurm_install() {
  local need=0 p
  for p in slurmctld slurmd slurm-client munge; do dpkg -s "$p" >/dev/null 2>&1 || need=1; done
  if [ "$need" = 1 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    # --no-install-recommends: 8 packages instead of 42.
    apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
  fi
}

slurm_configure() {
  [ -s /etc/munge/munge.key ] || mungekey --create --keyfile=/etc/munge/munge.key
  chown munge:munge /etc/munge/munge.key; chmod 0400 /etc/munge/munge.key
  # systemd would create /run/munge; without it we must.
  install -d -o munge -g munge -m 0755 /run/munge
  install -d -o slurm -g slurm -m 0755 /var/lib/slurm/slurmctld /var/log/slurm
  install -d -m 0755 /var/lib/slurm/slurmd
  cat > /etc/slurm/slurm.conf <<CONF
# Single-node Slurm for esrl's CI (controller and compute node on localhost).
ClusterName=ci
SlurmctldHost=localhost
SlurmUser=slurm
SlurmctldPort=6817
SlurmdPort=6818
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=/var/lib/slurm/slurmctld
SlurmdSpoolDir=/var/lib/slurm/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
# backfill every 1 s, the main scheduling loop every 2 s (defaults 30 and 60): requeued
# tasks start again within seconds on a tiny node
SchedulerParameters=bf_interval=1,sched_interval=2
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=/var/log/slurm/jobcomp.log
MinJobAge=300
# A requeued job waits cred_expire seconds (default 120) before it starts again.
AuthInfo=cred_expire=5
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
}

slurm_stop() {
  local p alive
  for p in "$SLURMD_PID" "$CTLD_PID"; do [ -n "$p" ] && kill -TERM "$p" 2>/dev/null || true; done
  for _ in $(seq 100); do
    alive=0
    for p in "$SLURMD_PID" "$CTLD_PID"; do [ -n "$p" ] && kill -0 "$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break; sleep 0.1
  done
  [ -n "$MUNGE_PID" ] && kill -TERM "$MUNGE_PID" 2>/dev/null || true
  for _ in $(seq 50); do [ -n "$MUNGE_PID" ] && kill -0 "$MUNGE_PID" 2>/dev/null || break; sleep 0.1; done
  # slurmctld runs as SlurmUser and cannot remove its pid file in /run.
  if [ -n "$CTLD_PID" ]; then rm -f /run/slurmctld.pid; fi
  MUNGE_PID=""; CTLD_PID=""; SLURMD_PID=""
}

slurm_start() {
  slurm_install
  slurm_configure
  SLURM_RUN=$(mktemp -d)
  runuser -u munge -- /usr/sbin/munged
  MUNGE_PID=$(cat /run/munge/munged.pid)
  munge -n | unmunge >/dev/null
  # -c: ignore state saved by an earlier start.
  /usr/sbin/slurmctld -D -c >"$SLURM_RUN/slurmctld.out" 2>&1 & CTLD_PID=$!
  /usr/sbin/slurmd -D -N localhost >"$SLURM_RUN/slurmd.out" 2>&1 & SLURMD_PID=$!
  local state=""
  for _ in $(seq 300); do
    state=$(sinfo -h -N -n localhost -o '%t' 2>/dev/null || true)
    [ "$state" = idle ] && break; sleep 0.2
  done
  if [ "$state" != idle ]; then
    echo "slurm node not idle (state '$state')"
    tail -n 30 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log || true
    return 1
  fi
  sinfo
}
