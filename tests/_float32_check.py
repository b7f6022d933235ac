"""Helper of tests/test_float32.py, run in a subprocess with JAX's default precision (float32,
``JAX_ENABLE_X64=0``; the suite's conftest switches float64 on in its own process)::

    JAX_ENABLE_X64=0 python tests/_float32_check.py OUT.npz HORIZON N_SAVE

writes to OUT.npz, for the paper's adaptive and robust circle runs shortened to HORIZON seconds
with their ``[solver]`` tolerances removed (so that the float32 defaults apply): the tip path
``{run}/x``, ``{run}/status``, ``{run}/n_steps``, ``{run}/rms_error``, ``{run}/dtype``; the error
messages of a load of the unchanged paper config (``load_error``) and of ``simulate`` at the
float64 defaults (``simulate_error_atol``) and at rtol 1e-7 (``simulate_error_rtol``); the
chord factor and its first two derivatives at ``chord/x`` (``chord/S``); and σ_min of nearly
singular Jacobians (``pinv/J``, ``pinv/smin``).  Nothing here asserts: the test compares against
float64 and NumPy in its own process.
"""

import sys

import jax

jax.config.update("jax_enable_x64", False)  # JAX's default, stated (an inherited JAX_ENABLE_X64=1 is overridden)

import dataclasses  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import ConfigError, load_run, run_from_dict  # noqa: E402
from hyriso_jax.controllers import damped_pinv  # noqa: E402
from hyriso_jax.runner import execute, with_horizon  # noqa: E402
from hyriso_jax.simulation import SolverConfig, default_float_dtype  # noqa: E402
from hyriso_jax.toml_io import read_run_toml  # noqa: E402
from hyriso_jax.xla_flags import enable_cpu_loop_kernels  # noqa: E402

enable_cpu_loop_kernels()
CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
CHORD_X = np.array([0.0, 0.05, 0.099, 0.1, 0.101, 0.15, 0.2, 0.3, 0.5, 0.7, 0.99, 1.0, 1.01, 1.5, 2.0, -0.2, -0.7])
PINV_SMIN = (1e-1, 1e-2, 1e-3, 3e-4, 1e-4)


def float32_run(name: str, horizon: float, n_save: int):
    path = CONFIGS / f"{name}.toml"
    data = read_run_toml(path)
    for key in ("rtol", "atol"):
        data["solver"].pop(key, None)
    rc = run_from_dict(data, str(path), path.parent)
    return with_horizon(rc, horizon, n_save)


def main(out: str, horizon: float, n_save: int):
    res = {"default_dtype": str(default_float_dtype())}
    try:
        load_run(CONFIGS / "circle_robust.toml")
        res["load_error"] = ""
    except ConfigError as exc:
        res["load_error"] = str(exc)
    for name in ("circle_adaptive", "circle_robust"):
        rc = float32_run(name, horizon, n_save)
        r = execute(rc)
        res.update({f"{name}/x": np.asarray(r.trajectory.x), f"{name}/status": r.metrics["status_name"],
                    f"{name}/n_steps": int(r.metrics["n_steps"]), f"{name}/rms_error": float(r.metrics["rms_error"]),
                    f"{name}/dtype": str(r.trajectory.x.dtype), f"{name}/q0_dtype": str(rc.scenario.q0.dtype),
                    f"{name}/solver": r.metrics["solver"]})
    sc = rc.scenario
    for key, cfg in (("atol", SolverConfig(rtol=1e-6, atol=1e-8)), ("rtol", SolverConfig(rtol=1e-7))):
        try:
            hj.simulate(sc, dataclasses.replace(rc.solver, rtol=cfg.rtol, atol=cfg.atol))
            res[f"simulate_error_{key}"] = ""
        except ValueError as exc:
            res[f"simulate_error_{key}"] = str(exc)

    def s012(x):
        return jnp.stack([hj.chord_factor(x), jax.grad(hj.chord_factor)(x), jax.grad(jax.grad(hj.chord_factor))(x)])

    xs = jnp.asarray(CHORD_X, jnp.float32)
    res["chord/x"] = np.asarray(xs)
    res["chord/S"] = np.asarray(jax.vmap(s012)(xs))
    res["chord/dtype"] = str(jax.vmap(s012)(xs).dtype)
    rng = np.random.default_rng(7)
    Js = []
    for smin in PINV_SMIN:
        for _ in range(20):
            U = np.linalg.qr(rng.normal(size=(2, 2)))[0]
            V = np.linalg.qr(rng.normal(size=(4, 4)))[0]
            Js.append(U @ np.diag([4.0, smin]) @ V[:2])
    J = jnp.asarray(np.array(Js), jnp.float32)
    res["pinv/J"] = np.asarray(J)
    res["pinv/smin"] = np.asarray(jax.vmap(lambda j: damped_pinv(j, 0.0, 0.0)[1])(J))
    np.savez(out, **{k: np.asarray(v) for k, v in res.items()})


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]))
