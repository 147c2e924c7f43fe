#!/usr/bin/env bash
# A whole job end to end, kphi against LIGGGHTS, once per code and core count (Speed issue).
#   benches/liggghts_whole_job.sh [PRESET] [CORES...]        (defaults: reduced, 1 2)
# kphi runs its preset's job (relative-cdt rolling, as LIGGGHTS has it) from nothing to its end —
# pour, settle, the immersion adjustments, the penetration — timed (`kphi bench --job whole`).
# LIGGGHTS replays the same job: `kphi bench --job whole --export-lammps` steps the job once
# (untimed, cached in target/kphi-bench/whole-PRESET/; delete the directory after a kernel
# change) and writes every event at its step — each poured batch at kphi's sites, the cut of
# the bed's top, friction and step changes, the intruder standing and then moving — and
# benches/liggghts/in.whole_job runs them (same materials and contact model as the phase
# windows, the intruder as an STL mesh with its force written every step). LIGGGHTS runs with
# the neighbour settings the phase windows' tuning chose (SKIN_D, default 0.25 d; BIN_D, the bin
# size in diameters, default 0 = LIGGGHTS' own, half the cut-off). The runs interleave the codes: kphi 1, LIGGGHTS 1, kphi 2, LIGGGHTS 2.
# Installs Debian's liggghts if missing (needs root and apt).
set -euo pipefail
cd "$(dirname "$0")/.."
preset=${1:-reduced}
shift || true
cores=("${@:-1 2}")
# shellcheck disable=SC2206
cores=(${cores[*]})
skin_d=${SKIN_D:-0.25}
bin_d=${BIN_D:-0}
if ! command -v liggghts >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liggghts >/dev/null
fi
cargo build --release -q
kphi=./target/release/kphi
work=target/kphi-bench/whole-$preset
if [[ ! -s $work/whole.in || ! -s $work/whole.vars ]]; then
    mkdir -p "$work"
    "$kphi" bench --job whole --preset "$preset" --threads 2 --export-lammps "$work"
fi
read -r z r len d < <(awk '$1=="intruder_z"{z=$2} $1=="intruder_radius"{r=$2} $1=="intruder_length"{l=$2} $1=="kphi_skin"{s=$2} END{print z, r, l, s / 0.15}' "$work/whole.vars")
python3 benches/liggghts/intruder_stl.py "$z" "$r" "$len" "$work/whole.stl"
skin=$(awk -v a="$skin_d" -v d="$d" 'BEGIN{print a * d}')
binsize=$(awk -v a="$bin_d" -v d="$d" 'BEGIN{print a * d}')
results=$work/whole.csv
echo "code,cores,wall_seconds,steps,particle_steps,particle_steps_per_s,loop_seconds" >"$results"
for c in "${cores[@]}"; do
    out=$("$kphi" bench --job whole --preset "$preset" --threads "$c")
    echo "$out" | sed "s/^/kphi $c core(s): /"
    wall=$(echo "$out" | awk -F= '$1=="wall_seconds"{print $2}')
    steps=$(echo "$out" | awk -F= '$1=="steps"{print $2}')
    ps=$(echo "$out" | awk -F= '$1=="particle_steps"{print $2}')
    echo "kphi,$c,$wall,$steps,$ps,$(awk -v p="$ps" -v w="$wall" 'BEGIN{printf "%.0f", p / w}'),$wall" >>"$results"
    vars=$(awk '{printf "-var %s %s ", $1, $2}' "$work/whole.vars")
    start=$(date +%s.%N)
    # shellcheck disable=SC2086
    mpirun --allow-run-as-root --oversubscribe -np "$c" liggghts -in benches/liggghts/in.whole_job \
        $vars -var replay "$work/whole.in" -var stl "$work/whole.stl" -var force "$work/force.$c" \
        -var skin "$skin" -var binsize "$binsize" -log "$work/log.$c" >/dev/null
    end=$(date +%s.%N)
    # "Loop time of T on P procs for S steps with N atoms", one line per `run`
    read -r loop lsteps lps < <(awk '/^Loop time/{t += $4; s += $9; ps += $9 * $12} END{printf "%.3f %d %.0f\n", t, s, ps}' "$work/log.$c")
    lwall=$(awk -v a="$start" -v b="$end" 'BEGIN{printf "%.1f", b - a}')
    echo "LIGGGHTS $c rank(s): wall ${lwall} s (stepping ${loop} s), $lsteps steps, $lps particle-steps"
    echo "LIGGGHTS,$c,$lwall,$lsteps,$lps,$(awk -v p="$lps" -v w="$lwall" 'BEGIN{printf "%.0f", p / w}'),$loop" >>"$results"
done
python3 - "$results" "$preset" "$skin_d" "$bin_d" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
by = {(r["code"], r["cores"]): r for r in rows}
print(f"\npreset {sys.argv[2]}, whole job end to end, once per code and core count; "
      f"LIGGGHTS skin {sys.argv[3]} d, bins {'default' if float(sys.argv[4]) == 0 else sys.argv[4] + ' d'}")
print("| cores | kphi (s) | LIGGGHTS (s) | LIGGGHTS stepping only (s) | kphi speed-up (LIGGGHTS s / kphi s) | kphi, M particle-steps/s | LIGGGHTS, M particle-steps/s |")
print("|---|---|---|---|---|---|---|")
for c in sorted({r["cores"] for r in rows}):
    k, l = by[("kphi", c)], by[("LIGGGHTS", c)]
    kw, lw = float(k["wall_seconds"]), float(l["wall_seconds"])
    print(f"| {c} | {kw:.0f} | {lw:.0f} | {float(l['loop_seconds']):.0f} | {lw / kw:.2f} | "
          f"{float(k['particle_steps_per_s']) / 1e6:.2f} | {float(l['particle_steps_per_s']) / 1e6:.2f} |")
PY
echo "figures: $results"
