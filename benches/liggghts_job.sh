#!/usr/bin/env bash
# Job-level throughput of kphi and LIGGGHTS, phase by phase, on the same states (Speed issue).
#   benches/liggghts_job.sh [ROUNDS] [STEPS] [PRESET]      (defaults 5, 2000, reduced)
# kphi runs its preset's job (relative-cdt rolling, as LIGGGHTS has it) once and caches three
# states under target/kphi-bench/job-PRESET/: the pour half done, the settling 2 000 steps in,
# the intruder at h/R = 1 (`kphi bench --job PHASE`). Each state is exported as a LIGGGHTS data
# file. Per round, for each phase and 1 and 2 cores, kphi resumes the state and runs STEPS steps
# of its own job loop, and LIGGGHTS steps the same grains for STEPS steps (benches/liggghts/
# in.job_window: same materials, step, walls, the intruder as a standing or moving STL mesh with
# its force summed every step). The rounds interleave the codes; the medians are printed as a
# table. LIGGGHTS' skin and bin size are tuned first on the settling state (fastest of the grid
# below, reported). Installs Debian's liggghts if missing (needs root and apt).
#
# What differs and is not timed alike: LIGGGHTS starts each window without tangential contact
# history (a data file carries none) and inserts no grains during the pour window, where kphi's
# window inserts the batches that fall due in it.
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-5}
steps=${2:-2000}
preset=${3:-reduced}
if ! command -v liggghts >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liggghts >/dev/null
fi
cargo build --release -q
kphi=./target/release/kphi
work=$(mktemp -d)
phases=(pour settle penetrate)
for phase in "${phases[@]}"; do
    "$kphi" bench --job "$phase" --preset "$preset" --steps 1 --threads 2 --export-lammps "$work" >/dev/null
    read -r z r len < <(awk '$1=="intruder_z"{z=$2} $1=="intruder_radius"{r=$2} $1=="intruder_length"{l=$2} END{print z, r, l}' "$work/$phase.vars")
    python3 benches/liggghts/intruder_stl.py "$z" "$r" "$len" "$work/$phase.stl"
done
kphi_window() { # phase threads -> particle-steps/s
    "$kphi" bench --job "$1" --preset "$preset" --steps "$steps" --threads "$2" | tail -1 | cut -d= -f2
}
lig_window() { # phase ranks skin binsize [steps] -> particle-steps/s
    local n=${5:-$steps}
    local vars
    vars=$(awk '{printf "-var %s %s ", $1, $2}' "$work/$1.vars")
    # shellcheck disable=SC2086
    mpirun --allow-run-as-root --oversubscribe -np "$2" liggghts -in benches/liggghts/in.job_window \
        $vars -var data "$work/$1.data" -var stl "$work/$1.stl" -var force "$work/force.$1" \
        -var skin "$3" -var binsize "$4" -var steps "$n" -log "$work/log.$1.$2" >/dev/null
    # "Loop time of T on P procs for S steps with N atoms" of the timed (second) run
    grep "Loop time" "$work/log.$1.$2" | tail -1 | awk '{print $12 * $9 / $4}'
}
# LIGGGHTS' neighbour settings: skin (m) × bin size (m; 0 = its default, half the cutoff).
d=$(awk '$1=="kphi_skin"{print $2 / 0.15}' "$work/settle.vars")
best_rate=0
for skin_d in 0.15 0.25 0.5; do
    for bin_d in 0 1; do
        skin=$(awk -v a="$skin_d" -v d="$d" 'BEGIN{print a * d}')
        bin=$(awk -v a="$bin_d" -v d="$d" 'BEGIN{print a * d}')
        rate=$(lig_window settle 1 "$skin" "$bin" 1000)
        printf 'LIGGGHTS tuning (settle, 1 rank, 1000 steps): skin %.2f d, bin %s: %.0f particle-steps/s\n' \
            "$skin_d" "$([[ $bin_d == 0 ]] && echo default || echo "$bin_d d")" "$rate"
        if awk -v a="$rate" -v b="$best_rate" 'BEGIN{exit !(a > b)}'; then
            best_rate=$rate best_skin=$skin best_bin=$bin best_label="skin $skin_d d, bin $([[ $bin_d == 0 ]] && echo default || echo "$bin_d d")"
        fi
    done
done
echo "LIGGGHTS runs with the fastest: $best_label"
results="$work/windows.csv"
echo "round,phase,code,cores,rate" >"$results"
for round in $(seq 1 "$rounds"); do
    for phase in "${phases[@]}"; do
        for cores in 1 2; do
            echo "$round,$phase,kphi,$cores,$(kphi_window "$phase" "$cores")" >>"$results"
            echo "$round,$phase,LIGGGHTS,$cores,$(lig_window "$phase" "$cores" "$best_skin" "$best_bin")" >>"$results"
        done
    done
    echo "round $round of $rounds done"
done
mkdir -p target/kphi-bench
cp "$results" "target/kphi-bench/liggghts_job_$preset.csv"
python3 - "$results" "$steps" "$preset" "$best_label" <<'EOF'
import csv, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
med = {}
for key in {(r["phase"], r["code"], r["cores"]) for r in rows}:
    med[key] = statistics.median(float(r["rate"]) for r in rows
                                 if (r["phase"], r["code"], r["cores"]) == key)
rounds = len({r["round"] for r in rows})
print(f"\npreset {sys.argv[3]}, windows of {sys.argv[2]} steps, medians of {rounds} interleaved rounds "
      f"(M particle-steps/s); LIGGGHTS {sys.argv[4]}")
print("| phase | kphi 1 core | LIGGGHTS 1 core | ratio | kphi 2 cores | LIGGGHTS 2 cores | ratio | kphi 1 → 2 |")
print("|---|---|---|---|---|---|---|---|")
for phase in ["pour", "settle", "penetrate"]:
    k1, l1 = med[(phase, "kphi", "1")], med[(phase, "LIGGGHTS", "1")]
    k2, l2 = med[(phase, "kphi", "2")], med[(phase, "LIGGGHTS", "2")]
    print(f"| {phase} | {k1/1e6:.2f} | {l1/1e6:.2f} | {k1/l1:.2f} | {k2/1e6:.2f} | {l2/1e6:.2f} | {k2/l2:.2f} | {k2/k1:.2f}× |")
EOF
echo "per-window figures: target/kphi-bench/liggghts_job_$preset.csv"
