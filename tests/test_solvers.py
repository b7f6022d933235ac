"""The Rosenbrock solver Rodas4: its order, and the stiff robust loop against a reference solve."""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax import config as hconfig  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402
from hyriso_jax.simulation import simulate  # noqa: E402
from hyriso_jax.solvers import Rodas4  # noqa: E402


def _pendulum(t, y, args):
    return jnp.stack([y[1], -jnp.sin(y[0]) + 0.3 * jnp.cos(t)])


def test_rodas4_converges_with_order_four():
    y0 = jnp.array([1.0, 0.0])
    term = diffrax.ODETerm(_pendulum)
    ref = diffrax.diffeqsolve(term, diffrax.Dopri8(), 0.0, 2.0, 1e-3, y0,
                              stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13), max_steps=100_000).ys[0]
    errs = []
    for dt in (0.2, 0.1, 0.05):
        y = diffrax.diffeqsolve(term, Rodas4(), 0.0, 2.0, dt, y0, max_steps=1000).ys[0]
        errs.append(float(jnp.max(jnp.abs(y - ref))))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders


def test_rodas4_is_stable_far_beyond_explicit_limits():
    # y' = -1e6 (y - cos t): explicit methods need h < ~3e-6; an L-stable method does not
    term = diffrax.ODETerm(lambda t, y, a: -1e6 * (y - jnp.cos(t)))
    sol = diffrax.diffeqsolve(term, Rodas4(), 0.0, 1.0, 0.05, jnp.array(0.0), max_steps=100)
    assert abs(float(sol.ys[0]) - np.cos(1.0)) < 1e-5


@pytest.fixture(scope="module")
def robust_run():
    rc = hconfig.load_run("configs/paper/circle_robust.toml")
    return with_horizon(rc, 1.0, 101)


def test_robust_loop_rodas4_matches_tight_reference(robust_run):
    rc = robust_run
    ref = simulate(rc.scenario, dataclasses.replace(rc.solver, solver="dopri8", rtol=1e-10, atol=1e-12, max_steps=400_000))
    tr = simulate(rc.scenario, dataclasses.replace(rc.solver, solver="rodas4"))
    assert int(tr.status) == 0 and int(ref.status) == 0
    dev = np.max(np.linalg.norm(np.asarray(tr.x) - np.asarray(ref.x), axis=1))
    assert dev < 1e-5, dev
    # the point of a stiff solver: far fewer steps than the explicit default
    ex = simulate(rc.scenario, rc.solver)
    assert int(tr.n_steps) < int(ex.n_steps) / 3
