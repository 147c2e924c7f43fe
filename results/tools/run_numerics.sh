#!/usr/bin/env bash
# The Numerics campaigns at `reduced` scale that share the Measurement beds (one database):
# the container knob (120 vs 200 mm) and the paired penetration time step (0.1–0.4 T_R), then
# the pooled analysis. Resumable: run it again after an interruption.
set -euo pipefail
cd "$(dirname "$0")/../.."
DB=${DB:-results/measurement.sqlite}
KPHI=${KPHI:-target/release/kphi}
$KPHI --db "$DB" run sweeps/confinement.toml --workers 2 || echo "confinement: some jobs failed"
$KPHI --db "$DB" run sweeps/convergence-dt.toml --workers 2 || echo "convergence-dt: some jobs failed"
for c in confinement convergence-dt; do
  $KPHI --db "$DB" analyse --campaign "$c"
done
