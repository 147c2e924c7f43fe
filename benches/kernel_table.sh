#!/usr/bin/env bash
# The README's kernel throughput table: kphi bench for N = 10³, 10⁴, 4×10⁴, 10⁵ grains on 1 and
# 2 threads (settled beds are cached under target/kphi-bench/ after the first run).
#   benches/kernel_table.sh [STEPS]     (default 1000)
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-1000}
cargo build --release -q
echo "| grains | 1 thread (M particle-steps/s) | 2 threads | 1 → 2 | bytes/grain |"
echo "|---|---|---|---|---|"
for n in 1000 10000 40000 100000; do
    out1=$(./target/release/kphi bench --grains "$n" --steps "$steps" --threads 1)
    out2=$(./target/release/kphi bench --grains "$n" --steps "$steps" --threads 2)
    r1=$(echo "$out1" | grep particle_steps_per_s | cut -d= -f2)
    r2=$(echo "$out2" | grep particle_steps_per_s | cut -d= -f2)
    mem=$(echo "$out2" | grep memory_per_grain_bytes | cut -d= -f2)
    awk -v n="$n" -v a="$r1" -v b="$r2" -v m="$mem" 'BEGIN { printf "| %d | %.2f | %.2f | %.2f× | %d |\n", n, a / 1e6, b / 1e6, b / a, m }'
done
