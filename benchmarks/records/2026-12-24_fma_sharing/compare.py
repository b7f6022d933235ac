"""Max relative difference (of an array's largest value) per run between two sharing.py outputs:
python compare.py sharing_fma_full.npz sharing_avx_full.npz"""
import sys

import numpy as np

a, b = np.load(sys.argv[1]), np.load(sys.argv[2])
for r in sorted({k.split("/")[0] for k in a}):
    w = max(float(np.nanmax(np.abs(a[k] - b[k])) / np.nanmax(np.abs(a[k]))) for k in a if k.startswith(r + "/"))
    print(f"{r:28s} {w:.1e}")
