#!/bin/bash
# rss_opt.py (the value and the gradient of CFG, default circle_robust, B = 16, one device) in
# the tree before (BEFORE, default /work/main) and after (AFTER, default /work/wt_exp, main with
# one_field_scan.patch applied) alternately, ROUNDS rounds (default 3); this machine's paths
HERE=$(cd "$(dirname "$0")" && pwd)
for r in $(seq "${ROUNDS:-3}"); do
  for mode in grad value; do
    for tree in "${BEFORE:-/work/main}" "${AFTER:-/work/wt_exp}"; do
      (cd "$tree" && PYTHONPATH="$tree" python "$HERE/rss_opt.py" "${CFG:-circle_robust}" "$mode" '{}' 2>&1 | tail -1)
    done
  done
done
