. /work/venv/bin/activate
for i in 1 2; do
for v in after before; do
  if [ $v = before ]; then cd /work/wt_b4; export PYTHONPATH=/work/wt_b4; else cd /work/main; unset PYTHONPATH; fi
  /usr/bin/time -f "$v wall %e s maxrss %M KB" env TOUT=/work/scratch/s24/ab/tout_$v python benchmarks/records/2026-12-24_evening/tunet.py 2>&1 | grep -v Warn > /work/scratch/s24/ab/ab_${v}_$i.log
  python -c "import hyriso_jax; print(hyriso_jax.__file__)" >> /work/scratch/s24/ab/ab_${v}_$i.log
  cp /work/scratch/s24/ab/tout_$v/summary.json /work/scratch/s24/ab/summary_${v}_$i.json
  uptime >> /work/scratch/s24/ab/ab_${v}_$i.log
done
done
echo DONE > /work/scratch/s24/ab/DONE
