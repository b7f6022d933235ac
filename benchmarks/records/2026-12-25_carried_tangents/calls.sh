#!/bin/bash
# Per-call cost of the forward gradient, the trees before (/work/wt_b4 = bbf1a84) and after
# (/work/main) alternately, ROUNDS rounds (default 4), best and median of 12 calls each (this
# machine's paths); CFG picks the job (default circle_adaptive).
HERE=$(cd "$(dirname "$0")" && pwd)
for round in $(seq "${ROUNDS:-4}"); do
  for tree in /work/wt_b4 /work/main; do
    (cd "$tree" && PYTHONPATH="$tree" python "$HERE/first_gradient.py" ${CFG:-circle_adaptive} 12 2>&1 | grep "first gradient" | cut -d';' -f1-3)
  done
done
