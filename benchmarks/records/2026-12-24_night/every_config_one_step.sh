cd /work/main; . /work/venv/bin/activate
for c in configs/tuning/*.toml; do n=$(basename $c .toml); rm -rf /work/scratch/s23/cli_$n
  /usr/bin/time -f "$n wall %e s" env HYRISO_CACHE_DIR=off python -m hyriso_jax.cli tune $c --out /work/scratch/s23/cli_$n --steps 1 --no-eval --no-progress 2>&1 | grep -v Warn | tail -2
  python -c "import json; s=json.load(open('/work/scratch/s23/cli_$n/summary.json')); print('$n devices', s['devices'], 'loss', s['initial_loss'])"
done
