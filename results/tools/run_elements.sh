#!/bin/bash
# Runs the triaxial element-test campaigns into results/elements.sqlite (resumable: rerun to
# continue) and exports their tables and figures. KPHI: the binary (default target/release/kphi).
set -u
cd "$(dirname "$0")/../.."
KPHI=${KPHI:-target/release/kphi}
DB=${DB:-results/elements.sqlite}
for sweep in element-frictionless element-table2; do
    "$KPHI" --db "$DB" run "sweeps/$sweep.toml" --workers 2 || echo "campaign $sweep: some jobs failed"
done
