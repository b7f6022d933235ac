"""The unrolled-scalar helpers behind the closed loop (hyriso_jax._unrolled)."""

import re

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax import _unrolled as u  # noqa: E402
from hyriso_jax.simulation import initial_state, vector_field  # noqa: E402


def test_structural_zeros_fold_and_values_add():
    x = jnp.asarray(2.5)
    assert u.is_zero(u.add(u.ZERO, u.ZERO)) and u.is_zero(u.mul(x, u.ZERO)) and u.is_zero(u.lin([0.0, 0.0], [x, x]))
    assert u.mul(1.0, x) is x and u.add(u.ZERO, x) is x
    assert float(u.sub(x, u.ZERO, 1.0 * x)) == 0.0
    assert float(u.dot([x, u.ZERO, x], [x, x, 2.0])) == pytest.approx(2.5**2 + 5.0)
    np.testing.assert_array_equal(np.asarray(u.stack([[x, u.ZERO]], x)), [[2.5, 0.0]])


@pytest.mark.parametrize("x0", [-2.0, 0.0, 0.7, 3.1])
def test_sincos_derivatives_of_every_order_match_sin_and_cos(x0):
    x = jnp.asarray(x0)
    d_ours, d_ref = (lambda y: u.sincos(y)[0]), jnp.sin
    for order in range(4):
        np.testing.assert_allclose(float(d_ours(x)), float(d_ref(x)), rtol=1e-14, atol=1e-15, err_msg=f"order {order}")
        d_ours, d_ref = jax.grad(d_ours), jax.grad(d_ref)
    s, c = jax.vmap(u.sincos)(jnp.linspace(-3, 3, 7))
    np.testing.assert_allclose(np.asarray(s), np.sin(np.linspace(-3, 3, 7)), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(np.asarray(c), np.cos(np.linspace(-3, 3, 7)), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 4, 7])
def test_unrolled_cholesky_and_lu_solves_match_numpy(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    spd = A @ A.T + n * np.eye(n)
    general = np.eye(n) + 0.3 * rng.normal(size=(n, n))  # diagonally dominant enough: no pivoting needed
    b = rng.normal(size=n)
    rows = lambda M: [[jnp.asarray(M[i, j]) for j in range(n)] for i in range(n)]  # noqa: E731
    bl = [jnp.asarray(x) for x in b]
    x = np.array([float(v) for v in u.cholesky_solve(rows(spd), bl)])
    np.testing.assert_allclose(x, np.linalg.solve(spd, b), rtol=1e-12, atol=1e-13)
    x = np.array([float(v) for v in u.lu_solve(u.lu_factor(rows(general)), bl)])
    np.testing.assert_allclose(x, np.linalg.solve(general, b), rtol=1e-12, atol=1e-13)
    # structural zeros in an SPD matrix (a diagonal block) are skipped and give the same solution
    Mz = [[jnp.asarray(spd[i, i]) if i == j else u.ZERO for j in range(n)] for i in range(n)]
    x = np.array([float(v) for v in u.cholesky_solve(Mz, bl)])
    np.testing.assert_allclose(x, b / np.diag(spd), rtol=1e-14)


def test_dynamics_solve_spd_unrolled_is_the_unrolled_cholesky():
    from hyriso_jax.dynamics import solve_spd_unrolled

    M = [[jnp.asarray(4.0), jnp.asarray(1.0)], [jnp.asarray(1.0), jnp.asarray(3.0)]]
    b = [jnp.asarray(1.0), jnp.asarray(2.0)]
    assert [float(v) for v in solve_spd_unrolled(M, b)] == [float(v) for v in u.cholesky_solve(M, b)]


def test_barrier_is_the_identity_and_keeps_structural_zeros():
    a, b = jnp.asarray(1.25), jnp.asarray(-3.0)
    out = u.barrier([[a, u.ZERO], (b,)])
    assert u.is_zero(out[0][1])
    assert float(out[0][0]) == 1.25 and float(out[1][0]) == -3.0
    assert jax.grad(lambda y: u.barrier([y * y])[0])(a) == pytest.approx(2.5)


@pytest.mark.parametrize("B", [3, u._PER_LEAF_MIN_BATCH + 5])
def test_barrier_is_the_identity_under_vmap_and_autodiff(B):
    """Both batched forms of the barrier (stacked below ``_PER_LEAF_MIN_BATCH``, per leaf above),
    nested, with an unbatched leaf, and through forward and reverse mode."""

    def f(x, c):
        a, b, cc = u.barrier((jnp.sin(x[0]) * x[1], jnp.cos(x[1]) + x[0], c))
        return a * b + a**2 * cc

    def ref(x, c):
        a, b = jnp.sin(x[0]) * x[1], jnp.cos(x[1]) + x[0]
        return a * b + a**2 * c

    X = jnp.stack([jnp.linspace(-1.0, 1.0, B), jnp.linspace(0.5, 2.0, B)], axis=1)
    c = jnp.asarray(0.7)
    for fun in (lambda g: g, jax.grad, jax.hessian, lambda g: (lambda x, c: jax.jvp(lambda x_: g(x_, c), (x,), (x,))[1])):
        got = jax.vmap(fun(f), in_axes=(0, None))(X, c)
        want = jax.vmap(fun(ref), in_axes=(0, None))(X, c)
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-13, atol=1e-14)
    XX = jnp.stack([X, 2.0 * X])
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.vmap(f, in_axes=(0, None)), in_axes=(0, None))(XX, c)),
                               np.asarray(jax.vmap(jax.vmap(ref, in_axes=(0, None)), in_axes=(0, None))(XX, c)), rtol=1e-13)
    total = lambda g: lambda X, c: jnp.sum(jax.vmap(g, in_axes=(0, None))(X, c))  # noqa: E731
    for argnum in (0, 1):  # reverse mode over the batch, into a batched and an unbatched leaf
        np.testing.assert_allclose(np.asarray(jax.grad(total(f), argnum)(X, c)), np.asarray(jax.grad(total(ref), argnum)(X, c)),
                                   rtol=1e-12)


@pytest.mark.parametrize("B", [2, u._PER_LEAF_MIN_BATCH])
def test_compiled_closed_loop_evaluates_each_angle_once(B):
    """XLA on CPU re-evaluates element-wise producers in every fusion that uses them; before
    ``sincos`` the vmapped closed loop held 131 sines for 7 distinct angles (4 links, 2 half
    bending angles, the reference's phase)."""
    robot = hj.paper_robot()
    sc = hj.Scenario(robot, hj.AdaptiveController(robot), hj.paper_circle(),
                     jnp.asarray([0.3, 0.4, 0.2, 0.1]), jnp.zeros(4), jnp.asarray(1.0))
    arrays, static = eqx.partition(sc, eqx.is_array)
    y = jax.tree.map(lambda l: l + 0.01 * jnp.arange(B, dtype=l.dtype).reshape((B,) + (1,) * l.ndim), initial_state(sc))
    f = jax.jit(jax.vmap(lambda t, y_: vector_field(t, y_, eqx.combine(arrays, static))))
    text = f.lower(jnp.linspace(0.1, 0.2, B), y).compile().as_text()
    n_sin = len(re.findall(r"\bsine\(", text))
    assert 1 <= n_sin <= 8, f"{n_sin} sine ops in the compiled closed loop"
