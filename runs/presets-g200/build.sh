#!/bin/bash
# Presets from the finished CPG runs (200 generations), broad-tempo filters, then their adaptive
# versions; staged here and installed into presets/corob after comparison (issue 16).
set -e
cd "$(dirname "$0")/../.."
export COROB_PRESETS="$PWD/runs/presets-g200"
for run in cpg-normal-seeded cpg-short-seeded; do
  "${COROB_PY:-.venv/bin/python}" -m corob.cli presets --from-run runs/$run --objective tempo --filter-pop 92 --filter-gens 60 --workers 2
  for f in runs/presets-g200/corob/$run-m?.json runs/presets-g200/corob/$run-r?.json; do
    [ -e "$f" ] || continue
    n=$(basename "$f" .json)
    [ -e "runs/presets-g200/corob/$n-adaptive.json" ] || "${COROB_PY:-.venv/bin/python}" -m corob.cli presets --adaptive "$n" --workers 2
  done
done
echo BUILD-DONE
