"""The solvers of ``hyriso_jax.solvers``: Tsit5 against diffrax's (same method) and its order;
the stiff ones (Rodas4, ESDIRK5): order, stability, the tableau against an independent solve,
and the stiff robust loop against a reference solve."""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402

import diffrax  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax import config as hconfig  # noqa: E402
from hyriso_jax.config import solver_config  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402
from hyriso_jax.simulation import SolverConfig, simulate, step_size_controller  # noqa: E402
from hyriso_jax.solvers import _KA, _KB, _KG, ESDIRK5, Adams, Rodas4, Tsit5  # noqa: E402


def _named(config, name, **settings):
    """``config`` with the solver named ``name`` (the TOML names) and ``settings`` changed."""
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.name != "solver"}
    return solver_config(name, **{**fields, **settings})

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


@pytest.fixture(scope="module")
def robust_reference(robust_run):
    rc = robust_run
    return simulate(rc.scenario, _named(rc.solver, "dopri8", rtol=1e-10, atol=1e-12, max_steps=400_000))


def test_robust_loop_rodas4_matches_tight_reference(robust_run, robust_reference):
    rc, ref = robust_run, robust_reference
    tr = simulate(rc.scenario, _named(rc.solver, "rodas4"))
    assert int(tr.status) == 0 and int(ref.status) == 0
    dev = np.max(np.linalg.norm(np.asarray(tr.x) - np.asarray(ref.x), axis=1))
    assert dev < 1e-5, dev
    # the point of a stiff solver: far fewer steps than an explicit one
    ex = simulate(rc.scenario, _named(rc.solver, "tsit5"))
    assert int(tr.n_steps) < int(ex.n_steps) / 3


def _forced_oscillator(t, y, args):
    """A nonlinear second-order system with an extra first-order state z (like Θ̂)."""
    q, qd, z = y["q"], y["qd"], y["z"]
    qdd = -jnp.sin(q) - 0.4 * qd + 0.3 * jnp.cos(t) + 0.2 * z[:1]
    return {"q": qd, "qd": qdd, "z": jnp.stack([-z[0] + q[0] * qd[0], -0.5 * z[1] + z[0]])}


_Y0 = {"q": jnp.array([1.0]), "qd": jnp.array([0.0]), "z": jnp.array([0.5, -0.2])}


@pytest.mark.parametrize("solver", [ESDIRK5(newton_iterations=6), Tsit5()], ids=["esdirk5", "tsit5"])
def test_converges_with_order_five(solver):
    term = diffrax.ODETerm(_forced_oscillator)
    ref = diffrax.diffeqsolve(term, diffrax.Dopri8(), 0.0, 2.0, 1e-3, _Y0,
                              stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13), max_steps=100_000).ys
    errs = []
    for dt in (0.2, 0.1, 0.05):
        y = diffrax.diffeqsolve(term, solver, 0.0, 2.0, dt, _Y0, max_steps=1000).ys
        errs.append(max(float(jnp.max(jnp.abs(y[k][0] - ref[k][0]))) for k in ref))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 4.5), (errs, orders)


def test_esdirk5_step_on_a_linear_system_equals_the_butcher_tableau_solve():
    # y' = L y is solved exactly by the Newton iteration, so one step must equal the stage
    # system (I − h A⊗L) K = 1⊗(L y₀), y₁ = y₀ + h (bᵀ⊗I) K solved densely (independent of
    # the structured elimination, the unrolled LU and the predictors)
    rng = np.random.default_rng(0)
    n, m = 2, 3
    N = 2 * n + m
    L = rng.normal(size=(N, N))
    L[:n] = 0.0
    L[:n, n:2 * n] = np.eye(n)  # d q/dt = q̇
    L[n:2 * n, n:2 * n] -= 50.0 * np.eye(n)  # a stiff damping
    y0 = rng.normal(size=N)

    def split(x):
        return {"q": jnp.asarray(x[:n]), "qd": jnp.asarray(x[n:2 * n]), "z": jnp.asarray(x[2 * n:])}

    def vf(t, y, args):
        x = jnp.concatenate([y["q"], y["qd"], y["z"]])
        return split(jnp.asarray(L) @ x)

    h = 0.1
    solver = ESDIRK5()
    term = diffrax.ODETerm(vf)
    y1, err, _, _, _ = solver.step(term, 0.0, h, split(y0), None, solver.init(term, 0.0, h, split(y0), None), False)
    A = _KA + np.diag(np.r_[0.0, [_KG] * 6])
    K = np.linalg.solve(np.eye(7 * N) - h * np.kron(A, L), np.kron(np.ones(7), L @ y0))
    expect = y0 + h * np.kron(_KB, np.eye(N)) @ K
    got = np.concatenate([np.asarray(y1[k]) for k in ("q", "qd", "z")])
    np.testing.assert_allclose(got, expect, rtol=1e-11, atol=1e-12)
    assert all(np.all(np.isfinite(np.asarray(v))) for v in err.values())  # converged: a finite estimate


@pytest.mark.parametrize("dtype, tol", [(jnp.float64, 1e-6), (jnp.float32, 1e-5)])
def test_esdirk5_is_stable_far_beyond_explicit_limits(dtype, tol):
    # q̈ = −1e6 (q̇ − cos t): q̇ follows cos t within 1e-6, q = sin t; explicit methods need h < ~3e-6
    term = diffrax.ODETerm(lambda t, y, a: {"q": y["qd"], "qd": -1e6 * (y["qd"] - jnp.cos(t))})
    y0 = {"q": jnp.array([0.0], dtype), "qd": jnp.array([1.0], dtype)}
    sol = diffrax.diffeqsolve(term, ESDIRK5(), jnp.asarray(0.0, dtype), jnp.asarray(1.0, dtype),
                              jnp.asarray(0.05, dtype), y0, max_steps=100)
    assert sol.ys["q"].dtype == dtype  # float32 stays float32 (the GPU path)
    assert abs(float(sol.ys["q"][0, 0]) - np.sin(1.0)) < tol
    assert abs(float(sol.ys["qd"][0, 0]) - np.cos(1.0)) < 10 * tol


def test_esdirk5_needs_a_second_order_state():
    term = diffrax.ODETerm(_pendulum)
    with pytest.raises(TypeError, match="'q' and 'qd'"):
        diffrax.diffeqsolve(term, ESDIRK5(), 0.0, 1.0, 0.1, jnp.array([1.0, 0.0]))


def test_robust_loop_esdirk5_matches_tight_reference(robust_run, robust_reference):
    rc, ref = robust_run, robust_reference
    assert rc.solver.solver is None  # the config leaves it to the controller: ESDIRK5 for the robust law
    tr = simulate(rc.scenario, rc.solver)
    assert int(tr.status) == 0
    dev = np.max(np.linalg.norm(np.asarray(tr.x) - np.asarray(ref.x), axis=1))
    assert dev < 1e-5, dev
    ex = simulate(rc.scenario, _named(rc.solver, "tsit5"))
    assert int(tr.n_steps) < int(ex.n_steps) / 5


def test_auto_solver_picks_per_controller_kind():
    from hyriso_jax.controllers import AdaptiveController, ExactController, NominalController, RobustController
    from hyriso_jax.objective import reverse_mode_solver
    from hyriso_jax.simulation import resolve_solver

    robot = hj.paper_robot()
    ctrl = {"robust": RobustController(robot), "adaptive": AdaptiveController(robot), "exact": ExactController(robot),
            "nominal": NominalController(robot)}

    def _solver(config, kind, reverse_mode=False):
        if reverse_mode:
            return reverse_mode_solver(config, hj.Scenario(robot, ctrl[kind], hj.paper_circle(), jnp.zeros(4),
                                                           jnp.zeros(4), jnp.asarray(1.0)))
        return resolve_solver(config, ctrl[kind])

    auto = SolverConfig()
    assert auto.solver is None  # left to each controller (default_solver)
    assert isinstance(_solver(auto, "robust"), ESDIRK5)
    for kind in ("adaptive", "exact", "nominal"):
        assert isinstance(_solver(auto, kind), Tsit5)
    assert isinstance(_solver(solver_config("adams"), "adaptive"), Adams)
    assert isinstance(_solver(solver_config("tsit5"), "robust"), Tsit5)  # a named solver is kept
    assert isinstance(_solver(solver_config("diffrax_tsit5"), "adaptive"), diffrax.Tsit5)
    # a solve differentiated in reverse mode (the tuner) takes diffrax's Tsit5 (see _solver)
    assert isinstance(_solver(auto, "adaptive", reverse_mode=True), diffrax.Tsit5)
    assert isinstance(_solver(solver_config("adams"), "adaptive", reverse_mode=True), Adams)
    assert isinstance(_solver(auto, "robust", reverse_mode=True), ESDIRK5)
    # a run config that names no solver leaves it to each controller, so a sweep's robust controller is not put
    # on the explicit solver of its (adaptive) nominal run
    assert hconfig.load_run("configs/paper/circle_adaptive.toml").solver.solver is None


class _DampedField(eqx.Module):
    """q̈ = −k (q̇ − cos t) − q as a module holding k (a user's vector field with parameters)."""

    k: jax.Array

    def __call__(self, t, y, args):
        return {"q": y["qd"], "qd": -self.k * (y["qd"] - jnp.cos(t)) - y["q"]}


@pytest.mark.parametrize("carrier", ["args", "module"])
@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test_esdirk5_gradient_matches_finite_differences(mode, carrier):
    # d q(1)/dk through the solve, in the tuner's two modes (RecursiveCheckpointAdjoint and
    # jax.grad; ForwardMode and jax.jacfwd), for q̈ = −k (q̇ − cos t) − q with k in the solve's
    # args or in the vector field itself: the Jacobian inside the step carries no derivative
    # (its JVP rule), the Newton iterations do, so the derivative of the converged stages is
    # still the implicit one
    adjoint, derivative = {"reverse": (diffrax.RecursiveCheckpointAdjoint(), jax.grad),
                           "forward": (diffrax.ForwardMode(), jax.jacfwd)}[mode]

    def final_q(k):
        field = _DampedField(k) if carrier == "module" else (lambda t, y, a: _DampedField(a)(t, y, None))
        y0 = {"q": jnp.array([0.0]), "qd": jnp.array([0.0])}  # (q, q̇) = (sin t, cos t) only after a k-dependent transient
        sol = diffrax.diffeqsolve(diffrax.ODETerm(field), ESDIRK5(rtol=1e-10, atol=1e-12), 0.0, 1.0, 0.01, y0,
                                  args=None if carrier == "module" else k, max_steps=4000,
                                  stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-12), adjoint=adjoint)
        return sol.ys["q"][0, 0]

    k, h = jnp.asarray(20.0), 1e-2
    g = float(derivative(final_q)(k))
    fd = (float(final_q(k + h)) - float(final_q(k - h))) / (2 * h)
    assert np.isfinite(g) and abs(g) > 1e-4 and abs(g - fd) <= 1e-4 * abs(fd), (g, fd)


def _coupled_field(t, y, a):
    """A nonlinear second-order field with a parameter vector ``a`` and a quadrature state."""
    q, qd = y["q"], y["qd"]
    qdd = -a[0] * jnp.sin(q) - a[1] * qd * jnp.abs(qd) + jnp.cos(t) * q[::-1]
    return {"q": qd, "qd": qdd, "z": jnp.sum(q * q)[None] * a[2]}


def test_esdirk5_frozen_jacobian_differentiates_only_the_field_at_the_start():
    # the helper's JVP against an independent one: the tangent of f(t₀, x₀) is jax.jvp of the
    # field itself, the Jacobian's is zero, and the primal G matches jacfwd's rows to the
    # forward-difference error
    from hyriso_jax.solvers import _flat_field, _second_order_flatten, _value_and_frozen_jacobian

    y0 = {"q": jnp.array([0.3, -0.7]), "qd": jnp.array([0.2, 0.5]), "z": jnp.array([0.1])}
    x0, unflatten, n = _second_order_flatten(y0)
    a = jnp.array([2.0, 0.3, 1.5])
    flat = lambda t, x, a: _flat_field(_coupled_field, unflatten, t, x, a)  # noqa: E731
    call = lambda x, a: _value_and_frozen_jacobian(_coupled_field, 0.4, x, a, unflatten=unflatten, n=n)  # noqa: E731
    dx, da = jnp.array([1.0, -2.0, 0.5, 0.3, 0.7]), jnp.array([0.2, -1.0, 0.4])
    (f0, G), (f0_dot, G_dot) = jax.jvp(call, (x0, a), (dx, da))
    expect_f0, expect_dot = jax.jvp(lambda x, a: flat(0.4, x, a), (x0, a), (dx, da))
    np.testing.assert_allclose(f0, expect_f0, rtol=1e-14)  # a scan's body may round differently
    np.testing.assert_allclose(f0_dot, expect_dot, rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(G_dot, np.zeros(G.shape))
    np.testing.assert_allclose(G, jax.jacfwd(lambda x: flat(0.4, x, a))(x0)[n:], rtol=1e-6, atol=1e-7)
    # no tangent enters the N + 1 evaluations of the forward differences: the JVP's scan has the
    # primal's outputs, not twice as many (it had before the rule)
    jvp_jaxpr = jax.make_jaxpr(lambda x, a, dx, da: jax.jvp(call, (x, a), (dx, da)))(x0, a, dx, da)
    assert _scan_outputs(jax.make_jaxpr(call)(x0, a)) == [1]
    assert _scan_outputs(jvp_jaxpr) == [1]


def _scan_outputs(closed_jaxpr):
    """The number of outputs of every ``scan`` in a jaxpr, nested ones included."""
    counts = []
    for eqn in closed_jaxpr.jaxpr.eqns:
        if eqn.primitive.name == "scan":
            counts.append(len(eqn.outvars))
        for param in eqn.params.values():
            if hasattr(param, "jaxpr") and hasattr(param.jaxpr, "eqns"):
                counts += _scan_outputs(param)
    return counts


# --- Tsit5: diffrax's method with a vmap-friendly stage loop --------------------------------


def _tsit5_solve(solver, w, jump=None, rtol=1e-8, dt0=None, y0=None, t1=10.0):
    """The forced oscillator, time-scaled by w; with ``jump`` its forcing switches sign there."""
    # the closed loop's step-size control (a PI controller for Adams)
    ctrl = diffrax.ConstantStepSize() if dt0 is not None else step_size_controller(
        SolverConfig(rtol=rtol, atol=max(rtol * 1e-2, 1e-13)), solver, jump)
    y0 = _Y0 if y0 is None else y0
    t0, t1 = (jnp.asarray(v, y0["q"].dtype) for v in (0.0, t1))  # float32 state: float32 times

    def vf(t, y, a):
        dy = _forced_oscillator(t, y, None)
        if jump is not None:
            dy = dict(dy, qd=dy["qd"] + jnp.where(t < jump[0], 0.0, -0.6 * jnp.cos(t)))
        return jax.tree.map(lambda v: a * v, dy)

    sol = diffrax.diffeqsolve(diffrax.ODETerm(vf), solver, t0, t1, dt0, y0, args=w,
                              saveat=diffrax.SaveAt(ts=jnp.linspace(t0, t1, 41)),
                              stepsize_controller=ctrl, max_steps=20_000)
    return sol.ys, sol.stats["num_steps"], sol.stats["num_rejected_steps"]


_tsit5_jit = jax.jit(_tsit5_solve, static_argnums=(0, 3))


def _max_diff(a, b):
    return max(float(jnp.max(jnp.abs(a[k] - b[k]))) for k in a)


@pytest.mark.parametrize("rtol", [1e-5, 1e-9])
def test_tsit5_takes_diffrax_tsit5_steps_and_values(rtol):
    # the same tableau, error estimate and dense output: the same accepted and rejected steps
    # and, at the save times (interpolated), the same values up to rounding
    ours, theirs = _tsit5_jit(Tsit5(), 1.3, None, rtol), _tsit5_jit(diffrax.Tsit5(), 1.3, None, rtol)
    assert int(ours[1]) == int(theirs[1]) > 20 and int(ours[2]) == int(theirs[2])
    assert _max_diff(ours[0], theirs[0]) < 1e-12


def test_tsit5_vmapped_with_jumps_in_some_members_equals_single_solves():
    # the forcing of members 0 and 2 jumps (their first stage after it must be re-evaluated,
    # not taken from the step before), member 1's jump lies past the horizon; a batch
    # evaluates stage 0 for all when any needs it, which must not change anyone's result
    ws, jumps = jnp.array([0.8, 1.0, 1.3]), jnp.array([[2.5], [20.0], [7.1]])
    batched = jax.jit(jax.vmap(lambda w, j: _tsit5_solve(Tsit5(), w, j)))(ws, jumps)
    single = jax.jit(lambda w, j, solver: _tsit5_solve(solver, w, j), static_argnums=2)
    for i in range(3):
        ys, n, _ = single(ws[i], jumps[i], Tsit5())
        ys_ref, n_ref, _ = single(ws[i], jumps[i], diffrax.Tsit5())
        assert int(n) == int(batched[1][i]) == int(n_ref)
        assert _max_diff(ys, ys_ref) < 1e-11
        assert _max_diff(ys, jax.tree.map(lambda l: l[i], batched[0])) < 1e-12


def test_tsit5_reverse_mode_gradient_matches_diffrax_tsit5():
    def final(solver, w):
        return _tsit5_solve(solver, w, rtol=1e-9)[0]["q"][-1, 0]

    g = float(jax.jit(jax.grad(lambda w: final(Tsit5(), w)))(1.3))
    g_ref = float(jax.jit(jax.grad(lambda w: final(diffrax.Tsit5(), w)))(1.3))
    h = 1e-4
    fd = (float(final(Tsit5(), 1.3 + h)) - float(final(Tsit5(), 1.3 - h))) / (2 * h)
    assert abs(g) > 1e-3 and abs(g - g_ref) <= 1e-9 * abs(g_ref) and abs(g - fd) <= 1e-5 * abs(fd), (g, g_ref, fd)


@pytest.mark.parametrize("solver, tol", [(Tsit5(), 1e-4), (Adams(), 1e-3)], ids=["tsit5", "adams"])
def test_runs_in_float32(solver, tol):
    y0 = jax.tree.map(lambda v: v.astype(jnp.float32), _Y0)
    ys, _, _ = _tsit5_solve(solver, jnp.float32(1.3), None, 1e-5, y0=y0, t1=2.0)
    ref, _, _ = _tsit5_solve(Tsit5(), 1.3, None, 1e-10, t1=2.0)
    assert all(v.dtype == jnp.float32 for v in jax.tree.leaves(ys))
    assert _max_diff(jax.tree.map(lambda v: v.astype(jnp.float64), ys), ref) < tol


# --- Adams: variable-step Adams–Bashforth–Moulton (PECE) --------------------------------------


def test_adams_integrates_polynomials_of_its_order_exactly_on_variable_steps():
    # y' = P(t), deg P = k: once the order has risen to k, the predictor (order k) plus the
    # corrector (k + 1 points) integrate P exactly over any step, on any grid; the second
    # component (y' = sin 3t) makes the step-size controller vary the steps
    coeffs = np.array([0.3, -1.2, 0.7, 0.25, -0.05, 0.004])  # degree 5 = Adams().k

    def vf(t, y, args):
        return {"p": sum(c * t**i for i, c in enumerate(coeffs)) * jnp.ones(1), "s": jnp.sin(3.0 * t) * jnp.ones(1)}

    y0 = {"p": jnp.zeros(1), "s": jnp.zeros(1)}
    controller = step_size_controller(SolverConfig(rtol=1e-7, atol=1e-9), Adams(), None)  # the closed loop's
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vf), Adams(), 0.0, 6.0, 1e-3, y0, saveat=diffrax.SaveAt(steps=True),
                              stepsize_controller=controller, max_steps=2000)
    n = int(sol.stats["num_accepted_steps"])
    t = np.concatenate([[0.0], np.asarray(sol.ts[:n])])
    y = np.concatenate([[0.0], np.asarray(sol.ys["p"][:n, 0])])
    exact = np.polynomial.polynomial.polyval(t, np.concatenate([[0.0], coeffs / np.arange(1, 7)]))
    h = np.diff(t)
    assert n > 40 and h[5:].max() > 1.5 * h[5:].min(), (n, h.min(), h.max())  # variable steps
    # step 0 is the Euler start, steps 1..3 run at orders 2..4, from step 4 on at order 5
    np.testing.assert_allclose(np.diff(y)[4:], np.diff(exact)[4:], rtol=0, atol=1e-12)
    # ... and the Euler start errs by −h²P′(0)/2 + O(h³)
    np.testing.assert_allclose(np.diff(exact)[0] - np.diff(y)[0], h[0] ** 2 * coeffs[1] / 2, rtol=1e-3)


def _adams_jit(w, jump, rtol=1e-8):
    return _tsit5_solve(Adams(), w, jump, rtol)


def test_adams_with_jumps_matches_a_tight_reference_and_vmaps_like_single_solves():
    # the forcing of members 0 and 2 jumps (the differences must restart there), member 1's
    # jump lies past the horizon; a batch restarting some members must not change the others
    ws, jumps = jnp.array([0.8, 1.0, 1.3]), jnp.array([[2.5], [20.0], [7.1]])
    batched = jax.jit(jax.vmap(_adams_jit))(ws, jumps)
    single = jax.jit(_adams_jit)
    for i in range(3):
        ys, n, _ = single(ws[i], jumps[i])
        ref, _, _ = jax.jit(lambda w, j: _tsit5_solve(diffrax.Tsit5(), w, j, 1e-12))(ws[i], jumps[i])
        assert int(n) == int(batched[1][i])
        assert _max_diff(ys, jax.tree.map(lambda l: l[i], batched[0])) < 1e-12
        assert _max_diff(ys, ref) < 1e-6, _max_diff(ys, ref)


def test_adams_checks_its_order():
    with pytest.raises(ValueError, match="Adams.k: the predictor order must be in 2..12, got 1"):
        Adams(k=1)


def test_adaptive_loop_adams_matches_tight_reference():
    # on the adaptive loop (its start-up included) against Dopri8 at rtol 1e-10
    rc = with_horizon(hconfig.load_run("configs/paper/circle_adaptive.toml"), 3.0, 301)
    tr = simulate(rc.scenario, _named(rc.solver, "adams"))
    ref = simulate(rc.scenario, _named(rc.solver, "dopri8", rtol=1e-10, atol=1e-12))
    assert int(tr.status) == 0 and int(ref.status) == 0
    dev = np.max(np.linalg.norm(np.asarray(tr.x) - np.asarray(ref.x), axis=1))
    assert dev < 1e-5, dev
    thd = np.max(np.abs(np.asarray(tr.controller_state) - np.asarray(ref.controller_state)))
    assert thd < 1e-4 * np.max(np.abs(np.asarray(ref.controller_state))), thd
