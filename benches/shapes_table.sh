#!/usr/bin/env bash
# The README's shape and size table: kphi bench on settled beds of the same number of spheres
# and the same dt — monodisperse spheres, polydisperse spheres (Gaussian, sd 0.1 d, the
# per-grain-size path), dimers and trimers (counted in member spheres) — on 1 and 2 threads,
# interleaved in rounds so a noisy machine affects all rows alike.
#   benches/shapes_table.sh [GRAINS] [STEPS] [ROUNDS]   (default 10000 1000 3)
# Set KPHI_BASELINE=/path/to/older/kphi to add that build's sphere figure (e.g. the commit
# before clumps, to show that sphere scenes do not pay for them).
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-10000}
steps=${2:-1000}
rounds=${3:-3}
cargo build --release -q
declare -A best
rate() { "$@" | grep particle_steps_per_s | cut -d= -f2; }
rows=("sphere" "polydisperse" "dimer" "trimer")
[ -n "${KPHI_BASELINE:-}" ] && rows+=("baseline")
for round in $(seq "$rounds"); do
    for row in "${rows[@]}"; do
        for t in 1 2; do
            case $row in
                sphere) r=$(rate ./target/release/kphi bench --grains "$n" --steps "$steps" --threads $t) ;;
                polydisperse) r=$(rate ./target/release/kphi bench --grains "$n" --steps "$steps" --threads $t --polydisperse) ;;
                baseline) r=$(rate "$KPHI_BASELINE" bench --grains "$n" --steps "$steps" --threads $t) ;;
                *) r=$(rate ./target/release/kphi bench --grains "$n" --steps "$steps" --threads $t --shape "$row") ;;
            esac
            key="$row-$t"
            best[$key]=$(awk -v a="${best[$key]:-0}" -v b="$r" 'BEGIN { print (b > a ? b : a) }')
        done
    done
done
echo "| bed ($n spheres, dt 5e-5 s) | 1 thread (M particle-steps/s) | 2 threads | sphere / this (1 thread) | sphere / this (2 threads) |"
echo "|---|---|---|---|---|"
for row in "${rows[@]}"; do
    awk -v name="$row" -v a="${best[$row-1]}" -v b="${best[$row-2]}" -v s1="${best[sphere-1]}" -v s2="${best[sphere-2]}" \
        'BEGIN { printf "| %s | %.2f | %.2f | %.2f | %.2f |\n", name, a / 1e6, b / 1e6, s1 / a, s2 / b }'
done
echo "(best of $rounds rounds, $steps steps each after a 20-step warm-up)"
