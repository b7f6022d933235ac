"""Controller building blocks (Sec. III): the damped pseudo-inverse, the robust term (eq. 12), the
reference signals v and a (eq. 3 with the feed-forward Ẋ_d), the control laws and the controller
classes' gains and validation."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import CONTROLLERS, ConfigError, run_from_dict  # noqa: E402
from hyriso_jax.controllers import (  # noqa: E402
    AdaptiveController,
    ControlInputs,
    ExactController,
    NominalController,
    RobustController,
    damped_pinv,
    reference_signals,
    robust_term,
)
from hyriso_jax.references import paper_circle, paper_lines  # noqa: E402
from hyriso_jax.subtasks import ObstacleAvoidance, null_space_velocity  # noqa: E402

ROBOT = hj.paper_robot()
Q0 = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])
W = 0.25 * np.pi

pinv = jax.jit(damped_pinv)
signals = eqx.filter_jit(reference_signals)
robust = eqx.filter_jit(robust_term)
_tip = jax.jit(hj.tip_position)
_jac = jax.jit(hj.tip_jacobian)
_mid_point = jax.jit(lambda robot, q: hj.link_point(robot, q, 3, 0.5))
_psi = eqx.filter_jit(null_space_velocity)


def random_J(seed):
    return np.random.default_rng(seed).normal(size=(2, 4))


# --- damped pseudo-inverse -------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_pinv_without_damping_is_right_inverse(seed):
    J = random_J(seed)
    Jp, smin, mu2 = pinv(jnp.asarray(J), 0.0, 0.0)
    Jp = np.asarray(Jp)
    np.testing.assert_allclose(J @ Jp, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(Jp, J.T @ np.linalg.inv(J @ J.T), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(float(smin), np.linalg.svd(J, compute_uv=False).min(), rtol=1e-10)
    assert float(mu2) == 0.0


def test_pinv_at_paper_state_matches_numpy():
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0)))
    Jp, smin, _ = pinv(jnp.asarray(J), 0.0, 0.0)
    np.testing.assert_allclose(np.asarray(Jp), np.linalg.pinv(J), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(float(smin), np.linalg.svd(J, compute_uv=False)[-1], rtol=1e-10)


def test_pinv_sigma_min_nearly_rank_one():
    u = np.array([0.6, 0.8])
    J = np.outer(u, [1.0, 2.0, -0.5, 0.3]) + 1e-4 * random_J(9)
    _, smin, _ = pinv(jnp.asarray(J), 0.0, 0.0)
    np.testing.assert_allclose(float(smin), np.linalg.svd(J, compute_uv=False).min(), rtol=1e-6)


def test_pinv_damping_law_when_active():
    """σ_min < σ₀: μ² = μ_max² (1 − (σ_min/σ₀)²) and J⁺ = Jᵀ(JJᵀ + μ²I)⁻¹."""
    J = random_J(5)
    s = np.linalg.svd(J, compute_uv=False).min()
    thr, mu_max = 2.0 * s, 0.3
    Jp, smin, mu2 = pinv(jnp.asarray(J), thr, mu_max)
    mu2_expected = mu_max**2 * (1 - (s / thr) ** 2)
    np.testing.assert_allclose(float(mu2), mu2_expected, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(Jp), J.T @ np.linalg.inv(J @ J.T + mu2_expected * np.eye(2)), rtol=1e-10)
    # above the threshold the damping is off
    _, _, mu2_off = pinv(jnp.asarray(J), 0.5 * s, mu_max)
    assert float(mu2_off) == 0.0


@pytest.mark.parametrize(
    "J",
    [
        np.outer([0.6, 0.8], [1.0, 2.0, -0.5, 0.3]),  # rank one
        np.zeros((2, 4)),  # rank zero
        np.array([[1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0]]),  # parallel rows
    ],
)
def test_pinv_damped_is_finite_for_singular_J(J):
    Jp, smin, mu2 = pinv(jnp.asarray(J), 0.05, 0.1)
    assert np.all(np.isfinite(np.asarray(Jp)))
    assert float(smin) < 1e-6
    assert float(mu2) > 0
    np.testing.assert_allclose(float(mu2), 0.1**2 * (1 - (float(smin) / 0.05) ** 2), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(Jp), J.T @ np.linalg.inv(J @ J.T + float(mu2) * np.eye(2)), atol=1e-10)


# --- robust term (eq. 12) ----------------------------------------------------------------------------

ROBUST = RobustController(ROBOT, lam=12.0, rho=8.0, eps=0.1)
BETA = ROBOT.structure.n_theta


def _w(norm, seed=0):
    w = np.random.default_rng(seed).normal(size=BETA)
    return norm * w / np.linalg.norm(w)


@pytest.mark.parametrize("norm", [0.1001, 0.5, 3.0, 100.0])
def test_robust_term_outside_boundary_layer(norm):
    w = _w(norm)
    u = np.asarray(robust(ROBUST, jnp.asarray(w)))
    np.testing.assert_allclose(u, -8.0 * w / np.linalg.norm(w), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(u), 8.0, rtol=1e-12)


@pytest.mark.parametrize("norm", [1e-6, 0.01, 0.05, 0.0999])
def test_robust_term_inside_boundary_layer(norm):
    w = _w(norm, seed=1)
    u = np.asarray(robust(ROBUST, jnp.asarray(w)))
    np.testing.assert_allclose(u, -(8.0 / 0.1) * w, rtol=1e-12)


def test_robust_term_continuous_at_eps():
    w = _w(1.0, seed=2)
    below = np.asarray(robust(ROBUST, jnp.asarray(0.1 * (1 - 1e-10) * w)))
    at = np.asarray(robust(ROBUST, jnp.asarray(0.1 * w)))
    above = np.asarray(robust(ROBUST, jnp.asarray(0.1 * (1 + 1e-10) * w)))
    np.testing.assert_allclose(below, above, atol=1e-8)
    np.testing.assert_allclose(at, -8.0 * w, atol=1e-8)


def test_robust_term_finite_at_zero():
    u = robust(ROBUST, jnp.zeros(BETA))
    np.testing.assert_array_equal(np.asarray(u), np.zeros(BETA))
    Ju = jax.jacfwd(lambda w: robust_term(ROBUST, w))(jnp.zeros(BETA))
    np.testing.assert_allclose(np.asarray(Ju), -(8.0 / 0.1) * np.eye(BETA), rtol=1e-12)


def test_paper_rho_bounds_the_paper_uncertainty():
    """Eq. (11) with the paper's numbers: ‖Θ₀ − Θ₂‖ ≤ 7.576 ≤ ρ = 8."""
    ctrl = RobustController(ROBOT)
    bound = float(np.linalg.norm(np.asarray(ctrl.theta0) - np.asarray(hj.theta(ROBOT))))
    assert 7.57 < bound <= 7.576 <= float(ctrl.rho) == 8.0


# --- reference signals ---------------------------------------------------------------------------------

QD = np.array([0.3, -0.2, 0.5, -0.4])
T = 1.3


def _active_obstacle(robot=ROBOT, q=Q0, gap=0.5):
    """The paper's r, R and points, with one obstacle 0.5 m from the mid-point of the last link
    (between r and R, so the subtask is active)."""
    p = np.asarray(_mid_point(robot, jnp.asarray(q)))
    return ObstacleAvoidance(p + gap * np.array([0.6, -0.8]), 0.3, 0.7, [(2, 0.0), (3, 0.0), (3, 0.5)])


CASES = {
    "circle": (paper_circle(), ()),
    "circle+obstacle": (paper_circle(), (_active_obstacle(),)),
    "lines": (paper_lines(), ()),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_is_time_derivative_of_v_along_trajectory(case):
    """a (one jvp) equals (v(t+h, q+h q̇) − v(t−h, q−h q̇))/(2h).  (v does not depend on the
    controller class, which is static: one class keeps the compile count down.)"""
    ref, subtasks = CASES[case]
    ctrl = AdaptiveController(ROBOT)
    t, q, qd = (jnp.asarray(x) for x in (T + (5.0 if case == "lines" else 0.0), Q0, QD))  # t = 6.3 s on the lines: inside a segment
    rs = signals(ctrl, ROBOT, ref, subtasks, t, q, qd)
    h = 1e-5
    vp = signals(ctrl, ROBOT, ref, subtasks, t + h, q + h * qd, qd).v
    vm = signals(ctrl, ROBOT, ref, subtasks, t - h, q - h * qd, qd).v
    fd = (np.asarray(vp) - np.asarray(vm)) / (2 * h)
    assert np.linalg.norm(fd) > 1e-2
    np.testing.assert_allclose(np.asarray(rs.a), fd, rtol=1e-6, atol=1e-7 * np.linalg.norm(fd))


@pytest.mark.parametrize("case", ["circle", "circle+obstacle"])
def test_v_matches_eq3_with_feedforward(case):
    """v = J⁺(Ẋ_d − Λe) + (I − J⁺J)ψ, rebuilt from the model functions and the paper formula."""
    ref, subtasks = CASES[case]
    ctrl = AdaptiveController(ROBOT)
    rs = signals(ctrl, ROBOT, ref, subtasks, jnp.asarray(T), jnp.asarray(Q0), jnp.asarray(QD))
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0)))
    Jp = J.T @ np.linalg.inv(J @ J.T)
    xd = np.array([-0.75 + 1.75 * np.sin(W * T), 2.5 + np.cos(W * T)])
    xd_dot = np.array([1.75 * W * np.cos(W * T), -W * np.sin(W * T)])
    e = np.asarray(_tip(ROBOT, jnp.asarray(Q0))) - xd
    psi = np.asarray(_psi(subtasks, ROBOT, jnp.asarray(Q0)))
    if subtasks:
        assert np.linalg.norm(psi) > 1e-3
    v = Jp @ (xd_dot - 18.0 * e) + (np.eye(4) - Jp @ J) @ psi
    np.testing.assert_allclose(np.asarray(rs.v), v, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rs.e), e, atol=1e-13)
    np.testing.assert_allclose(np.asarray(rs.xd), xd, atol=1e-13)
    np.testing.assert_allclose(np.asarray(rs.J), J, atol=1e-13)
    # the null-space term leaves the task space alone: J v = Ẋ_d − Λe (eq. 4 once s = 0)
    np.testing.assert_allclose(J @ np.asarray(rs.v), xd_dot - 18.0 * e, atol=1e-11)


def test_feedforward_false_drops_Jpinv_xd_dot():
    ref, subtasks = CASES["circle+obstacle"]
    args = (ROBOT, ref, subtasks, jnp.asarray(T), jnp.asarray(Q0), jnp.asarray(QD))
    v_ff = np.asarray(signals(AdaptiveController(ROBOT), *args).v)
    v_lit = np.asarray(signals(AdaptiveController(ROBOT, feedforward=False), *args).v)
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0)))
    xd_dot = np.array([1.75 * W * np.cos(W * T), -W * np.sin(W * T)])
    np.testing.assert_allclose(v_ff - v_lit, J.T @ np.linalg.solve(J @ J.T, xd_dot), rtol=1e-10, atol=1e-12)


def test_reference_signals_report_damping():
    """With a threshold above σ_min(J) the damping is reported as active (μ² > 0)."""
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0)))
    s = np.linalg.svd(J, compute_uv=False).min()
    ctrl = AdaptiveController(ROBOT, pinv_threshold=2 * s, pinv_max_damping=0.2)
    rs = signals(ctrl, ROBOT, paper_circle(), (), jnp.asarray(T), jnp.asarray(Q0), jnp.asarray(QD))
    np.testing.assert_allclose(float(rs.sigma_min), s, rtol=1e-10)
    np.testing.assert_allclose(float(rs.pinv_damping), 0.04 * (1 - 0.25), rtol=1e-10)


# --- control laws ----------------------------------------------------------------------------------------


def _inputs(Y, s):
    """ControlInputs for the law methods: the regressor Y₂ (``n × β``) as ``[n][β]`` scalars and
    s as ``n`` scalars (only ``plant``, ``q`` and ``s`` are read by ``estimate``/``state_rate``)."""
    q = jnp.asarray(Q0)
    Yl = [[Y[j, k] for k in range(BETA)] for j in range(4)]
    inputs = ControlInputs(jnp.asarray(T), ROBOT, [q[j] for j in range(4)], None, None, None, [s[j] for j in range(4)])
    return inputs, Yl


def test_theta_estimate_and_adaptation_rate_per_kind():
    """Θ̂ of eq. (6) per law (``estimate``) and the adaptive law's state rate (``state_rate``,
    eq. 8); the laws without a state have none."""
    rng = np.random.default_rng(4)
    Y = jnp.asarray(rng.normal(size=(4, BETA)))
    s = jnp.asarray(rng.normal(size=4))
    inputs, Yl = _inputs(Y, s)
    th_true = hj.theta(ROBOT)
    th_state = jnp.asarray(rng.normal(size=BETA))
    ad = AdaptiveController(ROBOT)
    np.testing.assert_array_equal(np.asarray(ad.estimate(inputs, Yl, th_state)), np.asarray(th_state))
    np.testing.assert_array_equal(np.asarray(ad.initial_state(ROBOT)), np.full(BETA, 0.05))  # Θ̂(0) = Θ₀
    ex = ExactController(ROBOT)
    np.testing.assert_array_equal(np.asarray(ex.estimate(inputs, Yl, None)), np.asarray(th_true))
    nom = NominalController(ROBOT)
    np.testing.assert_array_equal(np.asarray(nom.estimate(inputs, Yl, None)), np.full(BETA, 0.05))
    rb = RobustController(ROBOT)
    w = np.asarray(Y).T @ np.asarray(s)
    u = -8.0 * w / np.linalg.norm(w) if np.linalg.norm(w) > 0.1 else -80.0 * w
    np.testing.assert_allclose(np.asarray(rb.estimate(inputs, Yl, None)), 0.05 + u, rtol=1e-12)
    for c in (ex, nom, rb):
        assert c.initial_state(ROBOT) is None and c.state_rate(inputs, Yl, None) is None
    # eq. (8): Θ̂̇ = −Γ Y₂ᵀ s, Γ = 2.75 I; the variant with Â: −Γ Y₂ᵀ Â s
    np.testing.assert_allclose(np.asarray(ad.state_rate(inputs, Yl, th_state)), -2.75 * w, rtol=1e-12)
    gains = np.array([2.0, 2.0, 0.1, 0.1])
    ad_hat = AdaptiveController(ROBOT, adaptation_gains=gains)
    np.testing.assert_allclose(np.asarray(ad_hat.state_rate(inputs, Yl, th_state)),
                               -2.75 * np.asarray(Y).T @ (gains * np.asarray(s)), rtol=1e-12)


# --- gains and validation ------------------------------------------------------------------------------------


def test_paper_controller_gains():
    """Sec. V-A: Λ = 18I (adaptive) / 12I (robust), K_s = I, Γ = 2.75, ρ = 8, ε = 0.1, Θ₀ = 0.05·1
    (the classes' defaults).  Each law carries only its own gains: Γ (and Â) the adaptive one,
    ρ and ε the robust one."""
    ad, rb = AdaptiveController(ROBOT), RobustController(ROBOT)
    np.testing.assert_array_equal(np.asarray(ad.lam), 18.0 * np.eye(2))
    np.testing.assert_array_equal(np.asarray(rb.lam), 12.0 * np.eye(2))
    for c in (ad, rb):
        np.testing.assert_array_equal(np.asarray(c.ks), np.ones(4))
        np.testing.assert_array_equal(np.asarray(c.theta0), np.full(BETA, 0.05))
        assert c.feedforward is True
    np.testing.assert_array_equal(np.asarray(ad.gamma), 2.75 * np.eye(BETA))
    assert ad.adaptation_gains is None
    assert float(rb.rho) == 8.0 and float(rb.eps) == 0.1
    assert not hasattr(ad, "rho") and not hasattr(ad, "eps") and not hasattr(rb, "gamma")
    for cls in (ExactController, NominalController):
        c = cls(ROBOT)
        np.testing.assert_array_equal(np.asarray(c.lam), 18.0 * np.eye(2))
        np.testing.assert_array_equal(np.asarray(c.ks), np.ones(4))
        np.testing.assert_array_equal(np.asarray(c.theta0), np.full(BETA, 0.05))
        assert not any(hasattr(c, k) for k in ("gamma", "rho", "eps", "adaptation_gains"))


def test_make_controller_accepts_vectors_and_matrices():
    c = AdaptiveController(ROBOT, lam=[3.0, 4.0], ks=[1.0, 2.0, 3.0, 4.0], gamma=np.full(BETA, 0.5))
    np.testing.assert_array_equal(np.asarray(c.lam), np.diag([3.0, 4.0]))
    np.testing.assert_array_equal(np.asarray(c.ks), [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(np.asarray(c.gamma), 0.5 * np.eye(BETA))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lam=-1.0), r"controller\.lam: must be positive"),
        (dict(lam=[[1.0, 0.0], [0.0, -2.0]]), r"controller\.lam: must be positive"),
        (dict(ks=-0.5), r"controller\.ks: must be positive"),
        (dict(ks=[1.0, 1.0, 0.0, 1.0]), r"controller\.ks: must be positive"),
        (dict(ks=[1.0, 1.0]), r"controller\.ks: expected a scalar or 4 numbers \(diagonal\)"),
        (dict(gamma=-2.75), r"controller\.gamma: must be positive"),
        (dict(kind="robust", eps=0.0), r"controller\.eps: expected a number > 0"),
        (dict(kind="robust", rho=-8.0), r"controller\.rho: expected a number >= 0"),
        (dict(kind="robust", rho=float("nan")), r"controller\.rho: must be finite"),
        (dict(lam=float("inf")), r"controller\.lam: must be finite"),
        (dict(pinv_threshold=-1e-3), r"pinv_threshold"),
        (dict(lam=[1.0, 2.0, 3.0]), r"lam: expected a scalar, a \(2,\) diagonal or a \(2, 2\) matrix"),
    ],
)
def test_make_controller_errors(kwargs, match):
    cls = CONTROLLERS[kwargs.pop("kind", "adaptive")][0]
    with pytest.raises(ValueError, match=match):
        cls(ROBOT, **kwargs)


def _run_table(controller):
    return dict(robot="paper_2R2S", horizon=1.0, q0=Q0.tolist(), reference=dict(kind="paper_circle"),
                controller=controller)


def test_unknown_kind_lists_allowed_kinds():
    """The controller kinds are a TOML notion now (``config.CONTROLLERS``): an unknown kind is
    refused there, naming the field and every allowed kind."""
    with pytest.raises(ConfigError, match=r"controller\.kind: unknown controller 'sliding'") as exc:
        run_from_dict(_run_table(dict(kind="sliding")))
    for k in CONTROLLERS:
        assert k in str(exc.value)
    for k, (cls, _) in CONTROLLERS.items():
        assert isinstance(run_from_dict(_run_table(dict(kind=k))).scenario.controller, cls)
