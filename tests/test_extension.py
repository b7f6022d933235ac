"""A controller, a reference and a subtask defined here, outside the package, run everywhere a
built-in one does: ``simulate``, ``batch_metrics``, a two-chunk resumable sweep and the tuner."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from jaxtyping import Array, Float  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.batch import batch_metrics  # noqa: E402
from hyriso_jax.controllers import reference_signals  # noqa: E402
from hyriso_jax.runner import RunConfig  # noqa: E402
from hyriso_jax.sweep import SweepConfig, load_results, run_sweep  # noqa: E402
from hyriso_jax.tune import GainSpec, TuneError, batch_loss, initial_z, loss_and_grad, make_objective, make_problem  # noqa: E402
from hyriso_jax.uncertainty import make_uncertainty, sample_key  # noqa: E402

Q0 = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])
HORIZON = 1.0


class TaskPD(hj.AbstractController):
    """p = Y₂(q, q̇, v, a) Θ₀ − K_s s − k_p Jᵀ e: the nominal model plus a task-space PD term,
    written with the library's public functions on arrays."""

    lam: Float[Array, "2 2"]
    kp: Float[Array, ""]
    ks: Float[Array, " n"]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    feedforward: bool = eqx.field(static=True, default=True)

    def control(self, inputs, state):
        q, qd = jnp.stack(inputs.q), jnp.stack(inputs.qd)
        rs = inputs.reference
        v, a, e, s = (jnp.stack(x) for x in (rs.v, rs.a, rs.e, inputs.s))
        J = jnp.stack([jnp.stack(row) for row in rs.J])
        Y = hj.regressor(inputs.plant, q, qd, v, a)
        return Y @ self.theta0 - self.ks * s - self.kp * (J.T @ e), None


class Ramp(hj.AbstractReference):
    """X_d moves from ``start`` at ``velocity`` until ``t_stop``, then holds (a kink at t_stop)."""

    start: Float[Array, " 2"]
    velocity: Float[Array, " 2"]
    t_stop: Float[Array, ""]

    def __call__(self, t):
        return self.start + self.velocity * jnp.minimum(t, self.t_stop)

    def breakpoints(self):
        return self.t_stop[None]


class Posture(hj.AbstractSubtask):
    """f = ½ w (q₁ − c)²: keeps the first joint near c through the null space."""

    center: Float[Array, ""]
    weight: Float[Array, ""]

    def potential(self, robot, q):
        return 0.5 * self.weight * (q[0] - self.center) ** 2


def _controller(kp=5.0, ks=1.0):
    f = lambda x: jnp.asarray(x, float)  # noqa: E731
    return TaskPD(lam=f(8.0 * np.eye(2)), kp=f(kp), ks=f(np.full(4, ks)), theta0=f(np.full(13, 0.05)),
                  pinv_threshold=f(0.0), pinv_max_damping=f(0.0))


def _scenario(weight=1.0):
    robot = hj.paper_robot()
    x0 = np.asarray(hj.tip_position(robot, jnp.asarray(Q0)))
    ref = Ramp(jnp.asarray(x0), jnp.asarray([0.2, -0.1]), jnp.asarray(0.6))
    return hj.Scenario(plant=robot, controller=_controller(), reference=ref, q0=jnp.asarray(Q0), qd0=jnp.zeros(4),
                       t1=jnp.asarray(HORIZON), subtasks=(Posture(jnp.asarray(-0.6), jnp.asarray(weight)),))


CONFIG = hj.SolverConfig(n_save=101)


@pytest.fixture(scope="module")
def run():
    sc = _scenario()
    return sc, hj.simulate(sc, CONFIG)


def test_user_classes_run_in_simulate_with_their_law(run):
    sc, tr = run
    assert int(tr.status) == 0
    assert tr.controller_state is None  # the PD law has no state of its own
    # the saved input is the user's law, recomputed from the saved states
    q, qd, e, s = (np.asarray(x) for x in (tr.q, tr.qd, tr.e, tr.s))
    J = np.asarray(jax.vmap(lambda qi: hj.tip_jacobian(sc.plant, qi))(jnp.asarray(q)))
    rs = jax.vmap(lambda t, qi, qdi: reference_signals(sc.controller, sc.plant, sc.reference, sc.subtasks, t, qi, qdi))(
        tr.t, tr.q, tr.qd)
    Y = np.asarray(jax.vmap(lambda *a: hj.regressor(sc.plant, *a))(tr.q, tr.qd, rs.v, rs.a))
    np.testing.assert_allclose(s, qd - np.asarray(rs.v), rtol=1e-10, atol=1e-12)
    p = Y @ np.full(13, 0.05) - 1.0 * s - 5.0 * np.einsum("tcj,tc->tj", J, e)
    np.testing.assert_allclose(np.asarray(tr.p), p, rtol=1e-9, atol=1e-10)
    # the user's reference is what the loop tracked: xd(t) and e = x − xd
    ref = sc.reference
    xd = np.asarray(ref.start)[None] + np.asarray(ref.velocity)[None] * np.minimum(np.asarray(tr.t), 0.6)[:, None]
    np.testing.assert_allclose(np.asarray(tr.xd), xd, rtol=0, atol=1e-12)
    # the run stays near the moving target (the law is the user's, not a built-in one)
    assert np.max(np.linalg.norm(e, axis=1)) < 0.3


def test_user_subtask_acts_through_the_null_space(run):
    sc, tr = run
    off = hj.simulate(eqx.tree_at(lambda s: s.subtasks[0].weight, sc, jnp.asarray(0.0)), CONFIG)
    # the posture potential ends lower with the subtask on than with weight 0 (same structure)
    f_on = (np.asarray(tr.q)[-1, 0] + 0.6) ** 2
    f_off = (np.asarray(off.q)[-1, 0] + 0.6) ** 2
    assert f_on < 0.9 * f_off
    # and it does not change the task-space error dynamics much (eq. 4 holds up to the PD law)
    assert np.max(np.abs(np.asarray(tr.e) - np.asarray(off.e))) < 0.05


def _model(sc):
    return make_uncertainty(sc.plant, default={"dist": "uniform_rel", "rel": 0.1})


def test_user_classes_in_batch_metrics_equal_single_solves():
    sc = _scenario()
    model = _model(sc)
    res = batch_metrics(sc, {"pd": sc.controller}, model, 3, np.arange(4), CONFIG, n_devices=1)
    for i in (0, 3):
        sci = model.sample_scenario(sample_key(3, i), sc)
        m = hj.run_metrics(hj.simulate(sci, CONFIG), sci)
        np.testing.assert_allclose(res["pd"]["rms_error"][i], m["rms_error"], rtol=1e-9)
        assert int(res["pd"]["status"][i]) == 0


def test_user_classes_in_a_two_chunk_resumable_sweep(tmp_path):
    sc = _scenario()
    make = lambda: SweepConfig("user", RunConfig("user", sc, CONFIG), {"pd": _controller()}, _model(sc),  # noqa: E731
                               samples=4, chunk=2, seed=5)
    first = run_sweep(make(), tmp_path, progress=False, max_chunks=1, report=False)
    assert first["complete"] is False and first["chunks_done"] == 1
    summary = run_sweep(make(), tmp_path, progress=False, report=False)  # a new config object resumes
    assert summary["n_samples"] == 4
    r = load_results(tmp_path)
    ref = batch_metrics(sc, {"pd": _controller()}, _model(sc), 5, np.arange(4), CONFIG, n_devices=1, layout="sequential")
    np.testing.assert_allclose(r["pd/rms_error"], np.asarray(ref["pd"]["rms_error"]), rtol=1e-9)


def test_user_controller_gains_tune_by_gradient():
    """The PD law's own field kp (not one of the built-in gain names) tunes, by forward mode
    (one scalar), with the gradient of central differences; a field it lacks is refused."""
    sc = _scenario()
    problem = make_problem(sc, _model(sc), make_objective(), [GainSpec("kp", low=0.1)], 0,
                           hj.SolverConfig(max_steps=4096))
    assert problem.gradient == "forward"
    z = initial_z(problem.specs, sc)
    assert float(z["kp"]) == pytest.approx(np.log(5.0 - 0.1))
    (loss, _), g = loss_and_grad(z, problem, np.arange(2), n_devices=1)
    h = 1e-5
    up = batch_loss({"kp": z["kp"] + h}, problem, np.arange(2), n_devices=1)[0]
    down = batch_loss({"kp": z["kp"] - h}, problem, np.arange(2), n_devices=1)[0]
    fd = (float(up) - float(down)) / (2 * h)
    assert np.isfinite(float(loss)) and abs(fd) > 1e-8
    assert float(g["kp"]) == pytest.approx(fd, rel=1e-4, abs=1e-10)
    with pytest.raises(TuneError, match=r"unknown gain 'kd'; the TaskPD's tunable fields: \['lam', 'kp', 'ks'"):
        make_problem(sc, _model(sc), make_objective(), [GainSpec("kd")], 0, hj.SolverConfig(max_steps=4096))
    with pytest.raises(TuneError, match=r"gains.kp.shape: the TaskPD's kp is a scalar"):
        make_problem(sc, _model(sc), make_objective(), [GainSpec("kp", shape="diagonal")], 0, hj.SolverConfig())


def test_any_diffrax_solver_and_step_size_controller():
    import diffrax

    sc = eqx.tree_at(lambda s: s.controller, _scenario(), hj.AdaptiveController(hj.paper_robot()))
    ours = hj.simulate(sc, hj.SolverConfig(n_save=11, rtol=1e-9, atol=1e-11))
    theirs = hj.simulate(sc, hj.SolverConfig(n_save=11, solver=diffrax.Dopri5(),
                                             stepsize_controller=diffrax.PIDController(rtol=1e-9, atol=1e-11)))
    assert int(theirs.status) == 0
    np.testing.assert_allclose(np.asarray(theirs.q), np.asarray(ours.q), rtol=0, atol=1e-6)
    assert int(theirs.n_steps) != int(ours.n_steps)  # a different method really ran
    with pytest.raises(ValueError, match=r"solver\.solver: expected a diffrax\.AbstractSolver"):
        hj.SolverConfig(solver="tsit5")
    with pytest.raises(ValueError, match=r"solver\.stepsize_controller"):
        hj.SolverConfig(stepsize_controller="pid")
