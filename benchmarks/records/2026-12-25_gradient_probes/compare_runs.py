import sys
import numpy as np
a, b = np.load(sys.argv[1]), np.load(sys.argv[2])
worst = {}
for k in a.files:
    x, y = a[k], b[k]
    run = k.split("/")[0]
    if x.shape != y.shape:
        worst[run] = max(worst.get(run, 0), float("inf")); print("shape", k, x.shape, y.shape); continue
    if x.dtype.kind == "f":
        fin = np.isfinite(x) & np.isfinite(y)
        if not np.array_equal(np.isfinite(x), np.isfinite(y)):
            print("finite mask differs", k)
        d = np.max(np.abs(x[fin] - y[fin]) / np.maximum(np.abs(x[fin]), 1e-300)) if fin.any() else 0.0
        # relative to the array's scale, so that zeros crossing do not dominate
        ds = np.max(np.abs(x[fin] - y[fin])) / max(np.max(np.abs(x[fin])), 1e-300) if fin.any() else 0.0
        worst[run] = max(worst.get(run, 0), ds)
    else:
        if not np.array_equal(x, y):
            print("differs", k, x.ravel()[:5], y.ravel()[:5]); worst[run] = max(worst.get(run, 0), 1.0)
for r, w in worst.items():
    print(f"{r:28s} max |diff| / max |x| = {w:.2e}")
