"""Controller building blocks (Sec. III): the damped pseudo-inverse, the robust term (eq. 12), the
reference signals v and a (eq. 3 with the feed-forward Ẋ_d), and the controller factory."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.controllers import (  # noqa: E402
    KINDS,
    adaptation_input,
    adaptation_rate,
    damped_pinv,
    make_controller,
    paper_controller,
    reference_signals,
    robust_term,
    theta_estimate,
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

ROBUST = make_controller("robust", ROBOT, lam=12.0, rho=8.0, eps=0.1)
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
    ctrl = paper_controller("robust", ROBOT)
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
    controller kind, which is static: one kind keeps the compile count down.)"""
    ref, subtasks = CASES[case]
    ctrl = paper_controller("adaptive", ROBOT)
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
    ctrl = paper_controller("adaptive", ROBOT)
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
    v_ff = np.asarray(signals(paper_controller("adaptive", ROBOT), *args).v)
    v_lit = np.asarray(signals(paper_controller("adaptive", ROBOT, feedforward=False), *args).v)
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0)))
    xd_dot = np.array([1.75 * W * np.cos(W * T), -W * np.sin(W * T)])
    np.testing.assert_allclose(v_ff - v_lit, J.T @ np.linalg.solve(J @ J.T, xd_dot), rtol=1e-10, atol=1e-12)


def test_reference_signals_report_damping():
    """With a threshold above σ_min(J) the damping is reported as active (μ² > 0)."""
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0)))
    s = np.linalg.svd(J, compute_uv=False).min()
    ctrl = paper_controller("adaptive", ROBOT, pinv_threshold=2 * s, pinv_max_damping=0.2)
    rs = signals(ctrl, ROBOT, paper_circle(), (), jnp.asarray(T), jnp.asarray(Q0), jnp.asarray(QD))
    np.testing.assert_allclose(float(rs.sigma_min), s, rtol=1e-10)
    np.testing.assert_allclose(float(rs.damping), 0.04 * (1 - 0.25), rtol=1e-10)


# --- control laws ----------------------------------------------------------------------------------------


def test_theta_estimate_and_adaptation_rate_per_kind():
    rng = np.random.default_rng(4)
    Y = jnp.asarray(rng.normal(size=(4, BETA)))
    s = jnp.asarray(rng.normal(size=4))
    th_true = hj.theta(ROBOT)
    th_state = jnp.asarray(rng.normal(size=BETA))
    ad = paper_controller("adaptive", ROBOT)
    np.testing.assert_array_equal(np.asarray(theta_estimate(ad, th_true, th_state, Y.T @ s)), np.asarray(th_state))
    ex = paper_controller("exact", ROBOT)
    np.testing.assert_array_equal(np.asarray(theta_estimate(ex, th_true, None, Y.T @ s)), np.asarray(th_true))
    nom = paper_controller("nominal", ROBOT)
    np.testing.assert_array_equal(np.asarray(theta_estimate(nom, th_true, None, Y.T @ s)), np.full(BETA, 0.05))
    rb = paper_controller("robust", ROBOT)
    w = np.asarray(Y).T @ np.asarray(s)
    u = -8.0 * w / np.linalg.norm(w) if np.linalg.norm(w) > 0.1 else -80.0 * w
    np.testing.assert_allclose(np.asarray(theta_estimate(rb, th_true, None, Y.T @ s)), 0.05 + u, rtol=1e-12)
    # eq. (8): Θ̂̇ = −Γ Y₂ᵀ s, Γ = 2.75 I; the variant with Â: −Γ Y₂ᵀ Â s
    np.testing.assert_allclose(np.asarray(adaptation_rate(ad, Y.T @ adaptation_input(ad, s))), -2.75 * w, rtol=1e-12)
    gains = np.array([2.0, 2.0, 0.1, 0.1])
    ad_hat = paper_controller("adaptive", ROBOT, adaptation_gains=gains)
    np.testing.assert_allclose(np.asarray(adaptation_rate(ad_hat, Y.T @ adaptation_input(ad_hat, s))),
                               -2.75 * np.asarray(Y).T @ (gains * np.asarray(s)), rtol=1e-12)


# --- factory -----------------------------------------------------------------------------------------------


def test_paper_controller_gains():
    """Sec. V-A: Λ = 18I (adaptive) / 12I (robust), K_s = I, Γ = 2.75, ρ = 8, ε = 0.1, Θ₀ = 0.05·1."""
    ad, rb = paper_controller("adaptive", ROBOT), paper_controller("robust", ROBOT)
    np.testing.assert_array_equal(np.asarray(ad.lam), 18.0 * np.eye(2))
    np.testing.assert_array_equal(np.asarray(rb.lam), 12.0 * np.eye(2))
    for c in (ad, rb):
        np.testing.assert_array_equal(np.asarray(c.ks), np.ones(4))
        np.testing.assert_array_equal(np.asarray(c.gamma), 2.75 * np.eye(BETA))
        np.testing.assert_array_equal(np.asarray(c.theta0), np.full(BETA, 0.05))
        assert float(c.rho) == 8.0 and float(c.eps) == 0.1
        assert c.feedforward is True


def test_make_controller_accepts_vectors_and_matrices():
    c = make_controller("adaptive", ROBOT, lam=[3.0, 4.0], ks=[1.0, 2.0, 3.0, 4.0], gamma=np.full(BETA, 0.5))
    np.testing.assert_array_equal(np.asarray(c.lam), np.diag([3.0, 4.0]))
    np.testing.assert_array_equal(np.asarray(c.ks), [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(np.asarray(c.gamma), 0.5 * np.eye(BETA))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(kind="pid"), r"controller\.kind: unknown 'pid'"),
        (dict(lam=-1.0), r"controller\.lam: must be positive"),
        (dict(lam=[[1.0, 0.0], [0.0, -2.0]]), r"controller\.lam: must be positive"),
        (dict(ks=-0.5), r"controller\.ks: must be positive"),
        (dict(ks=[1.0, 1.0, 0.0, 1.0]), r"controller\.ks: must be positive"),
        (dict(gamma=-2.75), r"controller\.gamma: must be positive"),
        (dict(eps=0.0), r"controller\.eps: must be positive"),
        (dict(rho=-8.0), r"controller\.rho: must be >= 0"),
        (dict(pinv_threshold=-1e-3), r"pinv_threshold"),
        (dict(lam=[1.0, 2.0, 3.0]), r"lam: expected a scalar, a \(2,\) diagonal or a \(2, 2\) matrix"),
    ],
)
def test_make_controller_errors(kwargs, match):
    kind = kwargs.pop("kind", "adaptive")
    with pytest.raises(ValueError, match=match):
        make_controller(kind, ROBOT, **kwargs)


def test_unknown_kind_lists_allowed_kinds():
    with pytest.raises(ValueError) as exc:
        make_controller("sliding", ROBOT)
    for k in KINDS:
        assert k in str(exc.value)
