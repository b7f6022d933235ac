"""carried_tangents: the identity, whose tangent is not a symbolic zero once any input has one (hyriso_jax._tangents)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyriso_jax import load_run
from hyriso_jax._tangents import carried_tangents
from hyriso_jax.objective import TrackingCost
from hyriso_jax.simulation import initial_state, loop_terms


def _state(w):
    """A state with a leaf the input does not reach, one it does, and an integer leaf."""
    return {"free": jnp.zeros(3), "driven": 2.0 * w[:3], "count": jnp.arange(2)}


def test_values_and_tangents_are_those_of_the_state():
    w, dw = jnp.array([0.3, -1.2, 2.5, 0.7]), jnp.array([1.0, -2.0, 0.5, 3.0])
    y, dy = jax.jvp(lambda v: carried_tangents(_state(v), [v]), (w,), (dw,))
    y0 = _state(w)
    for k in y0:
        np.testing.assert_array_equal(y[k], y0[k])
    np.testing.assert_array_equal(dy["driven"], 2.0 * dw[:3])
    np.testing.assert_array_equal(dy["free"], np.zeros(3))
    assert dy["count"].dtype == jax.dtypes.float0


def test_a_free_leaf_is_differentiated_through():
    # ‖x‖ at x = 0 has an infinite derivative: JAX skips it for a symbolic zero (tangent 0) and
    # evaluates it for a carried zero (0 · ∞ = NaN), the limit documented in carried_tangents
    def norm_of_free(v, carry):
        y = _state(v)
        if carry:
            y = carried_tangents(y, [v])
        return jnp.sqrt(jnp.sum(y["free"] ** 2)) + jnp.sum(y["driven"])

    w = jnp.array([0.3, -1.2, 2.5, 0.7])
    plain = jax.jacfwd(lambda v: norm_of_free(v, False))(w)
    carried = jax.jacfwd(lambda v: norm_of_free(v, True))(w)
    np.testing.assert_array_equal(plain, [2.0, 2.0, 2.0, 0.0])
    assert np.isnan(carried).all()


def test_a_while_loop_gives_the_same_jacobian():
    # y_{k+1} = y_k + h (A y_k + w sin t_k): the loop's state starts free of w
    def final_state(w, carry):
        y0 = {"y": jnp.ones(2), "t": jnp.zeros(())}
        if carry:
            y0 = carried_tangents(y0, [w])

        def body(c):
            y, t = c["y"], c["t"]
            return {"y": y + 0.01 * (jnp.array([[-1.0, 0.5], [0.2, -0.8]]) @ y + w * jnp.sin(t)), "t": t + 0.01}

        return jax.lax.while_loop(lambda c: c["t"] < 1.0, body, y0)["y"]

    w = jnp.array([0.4, -0.9])
    plain = jax.jacfwd(lambda v: final_state(v, False))(w)
    carried = jax.jacfwd(lambda v: final_state(v, True))(w)
    np.testing.assert_array_equal(carried, plain)
    assert np.abs(plain).max() > 1e-3  # the loop does depend on w


@pytest.mark.parametrize("name, constant", [("circle_adaptive", {"collision"}), ("lines_adaptive_subtask", set())])
def test_the_tracking_cost_names_the_integrals_that_stay_constant(name, constant):
    # a forward-mode solve carries no tangent for these (simulation.solve): their rate must be 0
    sc = load_run(f"configs/paper/{name}.toml").scenario
    cost = TrackingCost(jnp.asarray(0.5), jnp.asarray(0.05))
    assert cost.constant_terms(sc) == constant
    rng = np.random.default_rng(0)
    for t in (0.0, 1.0, 7.3):
        y = initial_state(sc)
        y = {**y, "q": y["q"] + 0.3 * rng.standard_normal(y["q"].shape), "qd": jnp.asarray(rng.standard_normal(y["qd"].shape))}
        rates = cost.rates(jnp.asarray(t), y, loop_terms(jnp.asarray(t), y, sc), sc)
        assert set(rates) == set(cost.initial(sc))
        for k in constant:
            assert float(rates[k]) == 0.0


def test_the_carried_zeros_are_batched_like_the_anchors_tangents():
    # jacfwd's tangent axis: a carry no input reaches (the loop's clock t) must enter the loop
    # batched, or jax.vmap needs another round of the loop; its tangent is then (3,), not ()
    def final_state(w):
        y0 = carried_tangents({"y": jnp.ones(2), "t": jnp.zeros(())}, [w])

        def body(c):
            return {"y": c["y"] + 0.01 * (w[:2] * jnp.sin(c["t"]) - c["y"]), "t": c["t"] + 0.01}

        return jax.lax.while_loop(lambda c: c["t"] < 1.0, body, y0)["y"]

    jaxpr = jax.make_jaxpr(jax.jacfwd(final_state))(jnp.array([0.4, -0.9, 0.2]))
    (loop,) = [e for e in jaxpr.jaxpr.eqns if e.primitive.name == "while"]
    shapes = sorted(tuple(v.aval.shape) for v in loop.outvars)
    assert shapes == [(), (2,), (3,), (3, 2)]
