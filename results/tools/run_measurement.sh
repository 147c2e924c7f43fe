#!/usr/bin/env bash
# The Measurement campaigns at `reduced` scale, in one database, then the pooled analysis and
# the exports of results/measurement/. Resumable: run it again after an interruption.
set -euo pipefail
cd "$(dirname "$0")/../.."
DB=${DB:-results/measurement.sqlite}
KPHI=${KPHI:-target/release/kphi}
# `kphi run` exits 1 when a job failed (the rest still ran); the next campaign runs anyway.
$KPHI --db "$DB" run sweeps/measurement-paper.toml --workers 2 --field-sensitivity || echo "measurement-paper: some jobs failed"
$KPHI --db "$DB" run sweeps/measurement-insert.toml --workers 2 || echo "measurement-insert: some jobs failed"
$KPHI --db "$DB" run sweeps/frictionless.toml --workers 2 || echo "frictionless: some jobs failed"
for c in measurement-paper measurement-insert frictionless; do
  $KPHI --db "$DB" analyse --campaign "$c"
done
