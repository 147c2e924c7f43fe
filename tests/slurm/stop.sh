#!/usr/bin/env bash
# Stops the cluster tests/slurm/start.sh started in $LOCAL_SLURM_DIR, and only that one: its
# jobs are cancelled first (slurmstepd is detached, so killing slurmd would orphan them), then
# the daemons named by its PID files are stopped once their command line shows they are ours.
# --purge also deletes the state directory.
set -uo pipefail

DIR=${LOCAL_SLURM_DIR:?set LOCAL_SLURM_DIR to the state directory start.sh used}
CONF=$DIR/etc/slurm.conf
export SLURM_CONF=$CONF

alive() {
    local pid=$1
    [[ -r /proc/$pid/status ]] || return 1
    # Exited daemons linger as zombies until PID 1 reaps them.
    ! grep -q '^State:[[:space:]]*Z' "/proc/$pid/status"
}

ours() {
    local pid=$1 name=$2
    tr '\0' ' ' <"/proc/$pid/cmdline" 2>/dev/null | grep -q -- "$name" || return 1
    # slurmctld and slurmd name our config; munged names our socket.
    tr '\0' ' ' <"/proc/$pid/cmdline" 2>/dev/null | grep -q -- "$DIR"
}

if [[ -f $CONF ]] && [[ -f $DIR/run/slurmctld.pid ]]; then
    scancel --full --quiet --user="$(id -un)" 2>/dev/null || true
    for _ in $(seq 50); do
        [[ -z $(squeue -h 2>/dev/null) ]] && break
        sleep 0.2
    done
fi

# Step daemons left behind: those holding a socket in our spool directory.
for pid in $(pgrep -f '^slurmstepd' 2>/dev/null); do
    if ls -l "/proc/$pid/fd" 2>/dev/null | grep -q -- "$DIR/spool"; then
        pkill -KILL -P "$pid" 2>/dev/null || true
        kill -KILL "$pid" 2>/dev/null || true
    fi
done

for entry in slurmd-localhost:slurmd slurmctld:slurmctld munged:munged; do
    file=$DIR/run/${entry%%:*}.pid
    name=${entry##*:}
    [[ -f $file ]] || continue
    pid=$(cat "$file")
    if [[ -n $pid ]] && alive "$pid" && ours "$pid" "$name"; then
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 50); do
            alive "$pid" || break
            sleep 0.1
        done
        alive "$pid" && kill -KILL "$pid" 2>/dev/null
    fi
    rm -f "$file"
done

if [[ ${1:-} == --purge ]]; then
    rm -rf "$DIR"
fi
exit 0
