import json, sys, time
sys.path.insert(0, "/work/main/experiments")
import benchmark as b
out = {"date": time.strftime("%Y-%m-%d %H:%M"), "commit": "0a093ea"}
out["tuning"] = b.bench_tuning([16, 64], None, configs=["circle_adaptive", "circle_robust"], modes=("value", "forward"))
json.dump(out, open("/work/scratch/s21/afternoon.json", "w"), indent=1, default=str)
out["tune_cli"] = b.bench_tune_cli("circle_adaptive")
json.dump(out, open("/work/scratch/s21/afternoon.json", "w"), indent=1, default=str)
out["startup"] = b.bench_startup(["/work/main"], 1, False, rows_wanted=("simulate", "sweep"))
json.dump(out, open("/work/scratch/s21/afternoon.json", "w"), indent=1, default=str)
print("done")
