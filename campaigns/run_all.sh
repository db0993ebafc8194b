#!/bin/sh
# The reliability campaign (docs/reliability.md): every spec of this directory, in order,
# on the local pool at low priority. Rerunning skips the flights already finished.
# BATCH: flights that can share a batch fly together on the batched closed loop (the same
# flights, bitwise; docs/batched-loop.md); BATCH=1 flies every flight alone.
set -u
OUT=${OUT:-results/campaigns}
JOBS=${JOBS:-2}
BATCH=${BATCH:-16}
for spec in reliability-deccm faults-delay faults-delay-kf30 faults-noise faults-mismatch faults-eeb \
    faults-disturbance faults-motor-lag faults-gust faults-push reliability-baselines reliability-cancel; do
  nice -n 10 python -m decm_mj.cli sweep "campaigns/$spec.toml" --out "$OUT/$spec" --jobs "$JOBS" --batch-size "$BATCH" --quiet
  echo "$spec: exit $?"
done
