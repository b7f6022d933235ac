"""float32, JAX's default precision: the closed loop at the float32 tolerances against float64,
and the refusal of tolerances float32 does not resolve.

The float32 half runs in a subprocess with x64 off (``tests/_float32_check.py``; this process
runs in float64, see conftest.py): the paper's adaptive and robust circle, 2 s, at the float32
default tolerances (rtol = atol = 1e-5), the error messages, the chord factor and σ_min(J).
They are compared here with the same runs in float64 at the paper's tolerances (1e-6/1e-8) and
with NumPy/mpmath.  Stated tolerance: the float32 tip path within 2e-5 m of the float64 one (the
full 24 s runs differ by at most 1e-5 m, docs/design.md).
"""

import jax

jax.config.update("jax_enable_x64", True)

import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import mpmath  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.runner import execute, with_horizon  # noqa: E402
from hyriso_jax.simulation import DEFAULT_TOLERANCES, SolverConfig, tolerance_floor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HELPER = Path(__file__).resolve().parent / "_float32_check.py"
CONFIGS = ROOT / "configs" / "paper"
HORIZON, N_SAVE = 2.0, 201
TIP_TOL = 2e-5  # m
RUNS = ("circle_adaptive", "circle_robust")


@pytest.fixture(scope="module")
def f32(tmp_path_factory):
    out = tmp_path_factory.mktemp("f32") / "f32.npz"
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "EQX_ON_ERROR")}
    env.update(JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu", PYTHONPATH=os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, str(HELPER), str(out), str(HORIZON), str(N_SAVE)], env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def f64():
    out = {}
    for name in RUNS:
        rc = with_horizon(load_run(CONFIGS / f"{name}.toml"), HORIZON, N_SAVE)
        assert (rc.solver.rtol, rc.solver.atol) == (1e-6, 1e-8)
        out[name] = execute(rc)
    return out


def test_the_subprocess_ran_in_float32(f32):
    assert str(f32["default_dtype"]) == "float32"
    for name in RUNS:
        assert str(f32[f"{name}/q0_dtype"]) == "float32" and str(f32[f"{name}/dtype"]) == "float32"
    assert str(f32["circle_adaptive/solver"]) == "tsit5" and str(f32["circle_robust/solver"]) == "esdirk5"


@pytest.mark.parametrize("name", RUNS)
def test_float32_circle_finishes_close_to_float64(f32, f64, name):
    ref = f64[name]
    assert str(f32[f"{name}/status"]) == "success" and ref.metrics["status_name"] == "success"
    x32, x64 = f32[f"{name}/x"].astype(np.float64), np.asarray(ref.trajectory.x)
    assert x32.shape == x64.shape
    dev = np.max(np.linalg.norm(x32 - x64, axis=-1))
    assert dev < TIP_TOL, f"{name}: float32 tip path {dev:.2e} m from float64"
    np.testing.assert_allclose(float(f32[f"{name}/rms_error"]), ref.metrics["rms_error"], rtol=1e-4)
    # no step-count blow-up: before the float32 defaults the robust circle ran into max_steps
    # and the adaptive one took 4x the steps of float64; at rtol = atol = 1e-5 both take fewer
    # steps than float64 at its (tighter) tolerances
    assert int(f32[f"{name}/n_steps"]) <= ref.metrics["n_steps"], (int(f32[f"{name}/n_steps"]), ref.metrics["n_steps"])


def test_float32_refuses_tolerances_it_does_not_resolve(f32):
    load = str(f32["load_error"])
    assert "circle_robust.toml" in load or "_circle.toml" in load, load
    assert "solver.atol = 1e-08 is below what float32 resolves" in load and "jax_enable_x64" in load, load
    msg = str(f32["simulate_error_atol"])
    assert msg.startswith("solver.atol = 1e-08 is below what float32 resolves in the closed loop (atol >= 9.5e-06, "
                          "80 machine epsilons)"), msg
    assert "jax.config.update('jax_enable_x64', True)" in msg and "1e-05 in float32" in msg
    msg = str(f32["simulate_error_rtol"])
    assert msg.startswith("solver.rtol = 1e-07 is below what float32 resolves"), msg


def test_tolerances_per_dtype():
    assert SolverConfig().tolerances(jnp.float64) == DEFAULT_TOLERANCES["float64"] == (1e-6, 1e-8)
    assert SolverConfig().tolerances(jnp.float32) == DEFAULT_TOLERANCES["float32"] == (1e-5, 1e-5)
    assert SolverConfig(rtol=1e-3).tolerances(jnp.float32) == (1e-3, 1e-5)
    eps32, eps64 = float(np.finfo(np.float32).eps), float(np.finfo(np.float64).eps)
    assert tolerance_floor(jnp.float32) == (8 * eps32, 80 * eps32)
    assert tolerance_floor(jnp.float64) == (8 * eps64, 80 * eps64)
    assert SolverConfig(rtol=1e-6, atol=1e-5).tolerances(jnp.float32) == (1e-6, 1e-5)  # both at their floors
    assert SolverConfig(rtol=1e-12, atol=1e-13).tolerances(jnp.float64) == (1e-12, 1e-13)
    with pytest.raises(ValueError, match=r"solver\.atol = 1e-14 is below what float64 resolves"):
        SolverConfig(atol=1e-14).tolerances(jnp.float64)
    with pytest.raises(ValueError, match=r"solver\.rtol = 5e-07 is below what float32 resolves"):
        SolverConfig(rtol=5e-7).tolerances(jnp.float32)
    with pytest.raises(ValueError, match=r"solver\.atol = 5e-06 is below what float32 resolves .*atol >= 9\.5e-06"):
        SolverConfig(atol=5e-6).tolerances(jnp.float32)
    with pytest.raises(ValueError, match=r"solver\.stepsize_controller\.atol = 1e-08 is below what float32"):
        import diffrax

        SolverConfig(stepsize_controller=diffrax.PIDController(rtol=1e-4, atol=1e-8)).tolerances(jnp.float32)
    with pytest.raises(ValueError, match="float32 or float64; this scenario's arrays are float16"):
        SolverConfig().tolerances(jnp.float16)


def test_simulate_refuses_an_unsupported_dtype_before_computing():
    rc = with_horizon(load_run(CONFIGS / "circle_adaptive.toml"), 0.1, 3)
    sc16 = jax.tree.map(lambda x: x.astype(jnp.float16) if jnp.issubdtype(x.dtype, jnp.floating) else x, rc.scenario)
    with pytest.raises(ValueError, match="float16"):
        hj.simulate(sc16, rc.solver)


def _mp_chord(x):
    mpmath.mp.dps = 40
    f = lambda y: mpmath.sin(y / 2) / (y / 2) if y != 0 else mpmath.mpf(1)  # noqa: E731
    if x == 0:
        return [1.0, 0.0, -1.0 / 12]
    return [float(mpmath.diff(f, mpmath.mpf(float(x)), k)) for k in range(3)]


def test_float32_chord_factor_and_derivatives(f32):
    """S, S', S'' in float32 within 8 ε of the exact values at the float32 points (the direct
    form's S'' just above |x| = 0.1 was 260 ε off before the float32 series range)."""
    assert str(f32["chord/dtype"]) == "float32"
    eps = float(np.finfo(np.float32).eps)
    exact = np.array([_mp_chord(x) for x in f32["chord/x"].astype(np.float64)])
    np.testing.assert_allclose(f32["chord/S"].astype(np.float64), exact, rtol=0, atol=8 * eps)


def test_float32_sigma_min_of_nearly_singular_jacobians(f32):
    """σ_min(J) in float32 to 1e-3 relative down to σ_min = 1e-4 (‖J‖ = 4): the Gram-matrix
    difference used in float64 resolves only σ_min ≳ 1e-3 in float32 (it returned 0 for most
    J with σ_min = 3e-4, which the singular-Jacobian stop at 1e-4 took as singular)."""
    J = f32["pinv/J"].astype(np.float64)
    exact = np.linalg.svd(J, compute_uv=False)[:, -1]
    np.testing.assert_allclose(f32["pinv/smin"].astype(np.float64), exact, rtol=1e-3)
