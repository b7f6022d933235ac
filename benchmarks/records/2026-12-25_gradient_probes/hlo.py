"""Compile the B = 16 value and forward-mode gradient of configs/tuning/NAME.toml (one device, loop
kernels on) and write their compiled HLO to NAME_{value,grad}.hlo in the current folder.

    python hlo.py NAME    (from the repository root)
"""
import sys, re
name = sys.argv[1]
import jax
jax.config.update("jax_enable_x64", True)
from hyriso_jax.xla_flags import enable_cpu_loop_kernels
enable_cpu_loop_kernels()
import numpy as np
from hyriso_jax import tune as T
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
p = load_tune(f"configs/tuning/{name}.toml").problem
z = T.initial_z(p.specs, p.nominal)
idx = np.arange(16)
for mode in ("value", "grad"):
    if mode == "value":
        args, B = O._loss_args(z, p, idx, None)
        c = O._loss_jit.lower(*args).compile()
    else:
        c = O._lower_loss_and_grad(z, p, idx).compile()
    txt = c.compiled.as_text()
    open(f"{name}_{mode}.hlo", "w").write(txt)
    print(mode, "len", len(txt), "small_call", txt.count("xla_cpu_small_call"), "while(", txt.count(" while("), flush=True)
