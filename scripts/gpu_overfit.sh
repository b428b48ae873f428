#!/bin/bash
# One device call: overfit-and-replay (experiments/overfit.py) on the GPU -> $OUT/overfit_*.json
# Each run gets OVERFIT_TIMEOUT s (default 540): a cold first run spends ~5 min compiling.
source scripts/device_setup.sh || exit 1
for spec in "$@"; do  # each: NAME:EXTRA_FLAGS (comma-separated --config overrides)
  name=${spec%%:*}; extra=$(echo "${spec#*:}" | tr ',' ' ')
  timeout "${OVERFIT_TIMEOUT:-540}" python3 -m experiments.overfit --config experiments/configs/mia.py:overfit \
    --workdir "runs/overfit_$name" --overwrite $extra > "$OUT/overfit_$name.log" 2>&1
  echo "$name rc=$?"; grep "^step" "$OUT/overfit_$name.log" | tail -n 2
  cp "runs/overfit_$name/overfit.json" "$OUT/overfit_$name.json" 2>/dev/null
done
