#!/usr/bin/env bash
# Starts a real single-node Slurm cluster on loopback for the live test (tests/slurm_live.rs),
# from ../shared/reference/local-slurm-notes.md: Debian 12's slurmctld, slurmd and munge
# (installed with --no-install-recommends if missing), no systemd, no cgroups, every file under
# one private state directory, ports chosen by the caller. Idempotent: a second call with the
# same directory finds the cluster up and returns.
#
#   LOCAL_SLURM_DIR=/tmp/x LOCAL_SLURM_CTLD_PORT=17817 LOCAL_SLURM_SLURMD_PORT=17818 \
#       tests/slurm/start.sh && . /tmp/x/env.sh
#
# Exit codes: 0 up; 77 cannot install the packages (no package source); 78 not root; other: a
# real failure (the daemons this run started are stopped again, logs under $LOCAL_SLURM_DIR/log).
set -euo pipefail

DIR=${LOCAL_SLURM_DIR:?set LOCAL_SLURM_DIR to a private state directory}
CTLD_PORT=${LOCAL_SLURM_CTLD_PORT:-6817}
SLURMD_PORT=${LOCAL_SLURM_SLURMD_PORT:-6818}
TIMEOUT=${LOCAL_SLURM_TIMEOUT:-60}
CONF=$DIR/etc/slurm.conf

if [[ $(id -u) != 0 ]]; then
    echo "start.sh: needs root (slurmd switches to the job's user)" >&2
    exit 78
fi

if [[ -f $DIR/run/slurmctld.pid ]] && SLURM_CONF=$CONF scontrol ping 2>/dev/null | grep -q UP; then
    exit 0
fi

install_packages() {
    local packages=(slurmctld slurmd slurm-client munge)
    command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
        && command -v sbatch >/dev/null && return 0
    # Installing must start no system daemon: a policy-rc.d that forbids it, if none exists.
    local policy_created=0
    if [[ ! -e /usr/sbin/policy-rc.d ]]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod 755 /usr/sbin/policy-rc.d
        policy_created=1
    fi
    local ok=0
    if DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${packages[@]}" >"$DIR/log/apt.log" 2>&1; then
        ok=1
    elif apt-get update -qq >>"$DIR/log/apt.log" 2>&1 \
        && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${packages[@]}" >>"$DIR/log/apt.log" 2>&1; then
        ok=1
    fi
    [[ $policy_created == 1 ]] && rm -f /usr/sbin/policy-rc.d
    if [[ $ok != 1 ]]; then
        echo "start.sh: cannot install ${packages[*]} (see $DIR/log/apt.log)" >&2
        exit 77
    fi
}

mkdir -p "$DIR"/{etc,state,spool,run,log,munge,munge-run}
chmod 755 "$DIR" "$DIR/munge-run"
chmod 700 "$DIR/munge"
install_packages

for port in "$CTLD_PORT" "$SLURMD_PORT"; do
    if ss -ltn "( sport = :$port )" | grep -q LISTEN; then
        echo "start.sh: port $port is already in use" >&2
        exit 1
    fi
done

node_line=$(slurmd -C 2>/dev/null | head -1 | sed -e 's/^NodeName=[^ ]*/NodeName=localhost NodeAddr=127.0.0.1/')
[[ $node_line == NodeName=* ]] || node_line="NodeName=localhost NodeAddr=127.0.0.1 CPUs=$(nproc)"
cat >"$CONF" <<EOF
ClusterName=kphici
SlurmctldHost=localhost
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$DIR/munge-run/munge.socket
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool/slurmd-%n
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd-%n.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd-%n.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
MpiDefault=none
ReturnToService=2
MailProg=/bin/true
KillWait=5
InactiveLimit=0
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$DIR/log/jobcomp.txt
MinJobAge=86400
$node_line State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
echo "export SLURM_CONF=$CONF" >"$DIR/env.sh"
export SLURM_CONF=$CONF

started=()
fail() {
    echo "start.sh: $*" >&2
    for pidfile in "${started[@]}"; do
        [[ -f $pidfile ]] && kill "$(cat "$pidfile")" 2>/dev/null || true
    done
    exit 1
}

if [[ ! -f $DIR/munge/munge.key ]]; then
    mungekey -c -k "$DIR/munge/munge.key" 2>/dev/null \
        || dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none
    chmod 600 "$DIR/munge/munge.key"
fi
munged --socket="$DIR/munge-run/munge.socket" --key-file="$DIR/munge/munge.key" \
    --pid-file="$DIR/run/munged.pid" --log-file="$DIR/log/munged.log" \
    --seed-file="$DIR/munge/munge.seed" || fail "munged did not start (see $DIR/log/munged.log)"
started+=("$DIR/run/munged.pid")
slurmctld -f "$CONF" || fail "slurmctld did not start (see $DIR/log/slurmctld.log)"
started+=("$DIR/run/slurmctld.pid")
slurmd -f "$CONF" -N localhost || fail "slurmd did not start (see $DIR/log/slurmd-localhost.log)"
started+=("$DIR/run/slurmd-localhost.pid")

deadline=$((SECONDS + TIMEOUT))
until sinfo -h -n localhost -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'; do
    (( SECONDS < deadline )) || fail "the node did not become idle within ${TIMEOUT}s"
    state=$(sinfo -h -n localhost -o '%T' 2>/dev/null || true)
    if [[ $state == down* || $state == drain* ]]; then
        scontrol update NodeName=localhost State=RESUME 2>/dev/null || true
    fi
    sleep 0.2
done
# A warm-up job absorbs the controller's first scheduling pass (about 3 s).
job=$(sbatch --parsable -o /dev/null --wrap true | cut -d';' -f1) || fail "sbatch refused the warm-up job"
until [[ -z $(squeue -h -j "$job" 2>/dev/null) ]]; do
    (( SECONDS < deadline )) || fail "the warm-up job did not finish within ${TIMEOUT}s"
    sleep 0.2
done
echo "start.sh: Slurm up in $DIR (slurmctld on 127.0.0.1:$CTLD_PORT)"
