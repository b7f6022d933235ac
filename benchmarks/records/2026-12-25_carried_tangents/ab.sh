#!/bin/bash
# Runs first_gradient.py (and, with TUNE=1, a stamped 40-step `hyriso tune`) on the tree before
# (bbf1a84, as the worktree /work/wt_b4) and the tree after (/work/main), alternately, twice.
# Paths are this machine's; outputs under /work/scratch/s25.
set -u
HERE=$(cd "$(dirname "$0")" && pwd)
for round in 1 2; do
  for tree in /work/wt_b4 /work/main; do
    tag=$([ "$tree" = /work/main ] && echo after || echo before)
    for cfg in circle_adaptive circle_robust; do
      (cd "$tree" && PYTHONPATH="$tree" python "$HERE/first_gradient.py" $cfg 2>&1 | grep "first gradient")
    done
    if [ "${TUNE:-0}" = 1 ]; then
      rm -rf /work/scratch/s25/tune_$tag$round
      (cd "$tree" && PYTHONPATH="$tree" TOUT=/work/scratch/s25/tune_$tag$round /usr/bin/time -v python \
        "$HERE/../2026-12-24_evening/tunet.py" > "$HERE/tune_${tag}_$round.log" 2>&1)
      echo "$tag $round tune: $(grep -E '\] end$|Maximum resident' "$HERE/tune_${tag}_$round.log" | tr '\n' ' ')"
    fi
  done
done
