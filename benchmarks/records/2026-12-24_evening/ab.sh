. /work/venv/bin/activate
for i in 1 2; do
for v in before after; do
  if [ $v = before ]; then cd /work/wt_before; export PYTHONPATH=/work/wt_before; else cd /work/main; unset PYTHONPATH; fi
  /usr/bin/time -f "$v wall %e s maxrss %M KB" env TOUT=/work/scratch/s22/tout_$v python /work/scratch/s22/tunet.py 2>&1 | grep -v Warn | grep -v "loss_and_grad" > /work/scratch/s22/ab_${v}_$i.log
  python -c "import hyriso_jax; print(hyriso_jax.__file__)" >> /work/scratch/s22/ab_${v}_$i.log
done
done
