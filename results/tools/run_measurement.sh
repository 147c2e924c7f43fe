#!/usr/bin/env bash
# The Measurement campaigns at `reduced` scale, in one database, then the pooled analysis and
# the exports of results/measurement/. Resumable: run it again after an interruption.
set -euo pipefail
cd "$(dirname "$0")/../.."
DB=${DB:-results/measurement.sqlite}
KPHI=${KPHI:-target/release/kphi}
$KPHI --db "$DB" run sweeps/measurement-paper.toml --workers 2 --field-sensitivity
$KPHI --db "$DB" run sweeps/measurement-insert.toml --workers 2
$KPHI --db "$DB" run sweeps/frictionless.toml --workers 2
for c in measurement-paper measurement-insert frictionless; do
  $KPHI --db "$DB" analyse --campaign "$c"
done
