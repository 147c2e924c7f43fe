#!/usr/bin/env bash
# Side-by-side throughput of kphi and LIGGGHTS on the same settled bed, measured in one run.
#   benches/liggghts.sh [GRAINS] [STEPS]      (defaults 38000 and 2000)
# Installs Debian's liggghts if missing (needs root and apt). Prints both figures and ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
grains=${1:-38000}
steps=${2:-2000}
if ! command -v liggghts >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liggghts >/dev/null
fi
cargo build --release -q
work=$(mktemp -d)
bed="$work/bed.data"
kphi_rate() { ./target/release/kphi bench --grains "$grains" --steps "$steps" --threads "$1" "${@:2}" | tail -1 | cut -d= -f2; }
k1=$(kphi_rate 1 --export-lammps "$bed")
k2=$(kphi_rate 2)
radius=$(head -1 "$bed" | sed 's/.*container diameter \([^ ]*\) m.*/\1/' | awk '{print $1/2}')
lig() {
    mpirun --allow-run-as-root --oversubscribe -np "$1" liggghts -in benches/liggghts/in.bench \
        -var bed "$bed" -var radius "$radius" -var steps "$steps" -log "$work/log.$1" >/dev/null
    # "Loop time of T on P procs for S steps with N atoms" of the timed (second) run
    grep "Loop time" "$work/log.$1" | tail -1 | awk '{print $12 * $9 / $4}'
}
l1=$(lig 1)
l2=$(lig 2)
printf 'grains %s, steps %s\n' "$grains" "$steps"
printf 'kphi      1 thread : %12.0f particle-steps/s\n' "$k1"
printf 'kphi      2 threads: %12.0f particle-steps/s\n' "$k2"
printf 'LIGGGHTS  1 rank   : %12.0f particle-steps/s\n' "$l1"
printf 'LIGGGHTS  2 ranks  : %12.0f particle-steps/s\n' "$l2"
awk -v a="$k1" -v b="$l1" 'BEGIN { printf "ratio kphi/LIGGGHTS, 1 core : %.2f\n", a / b }'
awk -v a="$k2" -v b="$l2" 'BEGIN { printf "ratio kphi/LIGGGHTS, 2 cores: %.2f\n", a / b }'
awk -v a="$k2" -v b="$k1" 'BEGIN { printf "kphi 1 -> 2 threads        : %.2fx\n", a / b }'
