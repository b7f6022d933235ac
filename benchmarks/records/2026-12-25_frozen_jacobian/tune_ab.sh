#!/bin/bash
# `hyriso tune configs/tuning/circle_robust.toml` end to end (cache off, 2 devices, held-out
# evaluation included), the trees before (/work/wt_b4 = 5782c42) and after (/work/main)
# alternately, ROUNDS rounds (default 2); outputs under $OUT (default /tmp/tune_ab).
OUT=${OUT:-/tmp/tune_ab}
for round in $(seq "${ROUNDS:-2}"); do
  for tree in /work/wt_b4 /work/main; do
    tag=$(basename "$tree")_$round
    rm -rf "$OUT/$tag"
    start=$(date +%s.%N)
    (cd "$tree" && PYTHONPATH="$tree" HYRISO_CACHE_DIR=off /usr/bin/time -f "peak RSS %M kB" \
      python -m hyriso_jax.cli tune configs/tuning/circle_robust.toml --out "$OUT/$tag" --no-progress > "$OUT/$tag.log" 2>&1)
    echo "$tree round $round: $(echo "$(date +%s.%N) - $start" | bc) s end to end; $(tail -1 "$OUT/$tag.log")"
  done
done
