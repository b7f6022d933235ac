#!/bin/bash
# rss_opt.py (the gradient of CFG, default circle_robust, B = 16, one device) in the tree before
# (BEFORE, default /work/wt_b4 = 3326e00) and after (/work/main, here with fd_state_tangent.patch
# applied) alternately, ROUNDS rounds (default 3); this machine's paths
HERE=$(cd "$(dirname "$0")" && pwd)
for r in $(seq "${ROUNDS:-3}"); do
  for tree in "${BEFORE:-/work/wt_b4}" /work/main; do
    (cd "$tree" && PYTHONPATH="$tree" python "$HERE/rss_opt.py" "${CFG:-circle_robust}" "${MODE:-grad}" '{}' 2>&1 | tail -1)
  done
done
