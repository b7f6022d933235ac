#!/bin/bash
# The first forward-mode gradient (../2026-12-25_carried_tangents/first_gradient.py) and the later calls, the trees before (BEFORE, default /work/wt_b4 = 5782c42)
# and after (/work/main) alternately, ROUNDS rounds (default 3), best and median of N calls
# (default 8) each (this machine's paths); CFG picks the job (default circle_robust).
HERE=$(cd "$(dirname "$0")" && pwd)
for round in $(seq "${ROUNDS:-3}"); do
  for tree in "${BEFORE:-/work/wt_b4}" /work/main; do
    (cd "$tree" && PYTHONPATH="$tree" python "$HERE/../2026-12-25_carried_tangents/first_gradient.py" ${CFG:-circle_robust} ${N:-8} 2>&1 | grep "first gradient")
  done
done
