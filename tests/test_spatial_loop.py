"""The closed loop on a spatial robot (hyriso_jax.plant): the 3 × n pseudo-inverse, the
passivity identity of the exact law, the Lyapunov function of the adaptive law along a solve,
3D tip forces and spherical obstacles, the helix reference, and bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hyriso_jax as hj
from hyriso_jax import spatial_dynamics as sd
from hyriso_jax import spatial_kinematics as sk
from hyriso_jax.controllers import damped_pinv, reference_signals
from hyriso_jax.simulation import loop_terms
from hyriso_jax.subtasks import null_space_velocity, subtask_potential

RNG = np.random.default_rng(7)
ROBOT = hj.spatial_2r2s_robot()
Q0 = jnp.array([0.0, 0.6, 0.5, 0.2, 0.5, -0.2])


def _helix(robot=ROBOT, q0=Q0):
    """A helix about the base's z axis through the initial tip, climbing 4 cm/s."""
    tip = np.asarray(sk.tip_position(robot, q0))
    return hj.Helix(center=(0.0, 0.0, tip[2]), radius=float(np.hypot(tip[0], tip[1])), omega=0.25 * np.pi,
                    rise=0.04, phase=float(np.arctan2(tip[0], tip[1])))


def test_helix_reference_values_and_bad_input():
    ref = hj.Helix(center=(1.0, 2.0, 3.0), radius=0.5, omega=2.0, rise=0.1, phase=0.3)
    t = 0.7
    np.testing.assert_allclose(ref(jnp.asarray(t)), [1.0 + 0.5 * np.sin(2 * t + 0.3), 2.0 + 0.5 * np.cos(2 * t + 0.3),
                                                     3.0 + 0.1 * t], rtol=1e-15)
    assert np.allclose(sk.tip_position(ROBOT, Q0), _helix()(jnp.asarray(0.0)), atol=1e-14)
    with pytest.raises(ValueError, match=r"helix\.center: expected 3 numbers"):
        hj.Helix(center=(0.0, 1.0), radius=1.0, omega=1.0)
    with pytest.raises(ValueError, match=r"helix\.rise: must be finite"):
        hj.Helix(center=(0.0, 0.0, 1.0), radius=1.0, omega=1.0, rise=float("nan"))


def test_pseudo_inverse_of_a_position_task():
    """J⁺ = Jᵀ(JJᵀ + μ²I)⁻¹ and σ_min of a 3 × n Jacobian against numpy, plain and damped; at a
    repeated singular value (rows orthogonal, equal norms) σ_min and its gradient stay finite."""
    for _ in range(3):
        J = RNG.normal(size=(3, 6))
        Jp, smin, mu2 = damped_pinv(jnp.asarray(J), 0.0, 0.0)
        np.testing.assert_allclose(Jp, np.linalg.pinv(J), atol=1e-13)
        np.testing.assert_allclose(smin, np.linalg.svd(J)[1].min(), rtol=1e-12)
        assert float(mu2) == 0.0
        Jp, smin, mu2 = damped_pinv(jnp.asarray(J), 10.0, 0.5)
        assert 0 < float(mu2) < 0.25
        np.testing.assert_allclose(Jp, J.T @ np.linalg.inv(J @ J.T + float(mu2) * np.eye(3)), atol=1e-13)
    iso = jnp.asarray(np.hstack([2.0 * np.eye(3), np.zeros((3, 3))]))
    np.testing.assert_allclose(damped_pinv(iso, 0.0, 0.0)[1], 2.0, rtol=1e-7)
    g = jax.grad(lambda J: damped_pinv(J, 0.0, 0.0)[1])(iso)
    assert np.all(np.isfinite(np.asarray(g)))


def test_exact_law_gives_the_passivity_identity():
    """With Θ̂ the plant's Θ₂, eq. (6) in eq. (1) leaves M ṡ + (C + D + A K_s) s = 0, ṡ = q̈ − a:
    the loop's q̈, a and s on the spatial model, at random states, with a null-space subtask."""
    ctrl = hj.ExactController(ROBOT, ks=jnp.arange(1.0, 7.0))
    subtasks = (hj.JointCentring(Q0, 0.7),)
    sc = hj.Scenario(plant=ROBOT, controller=ctrl, reference=_helix(), q0=Q0, qd0=jnp.zeros(6), t1=jnp.asarray(1.0),
                     subtasks=subtasks)
    terms = jax.jit(lambda t, y: loop_terms(t, y, sc))
    signals = jax.jit(lambda t, q, qd: reference_signals(ctrl, ROBOT, sc.reference, subtasks, t, q, qd))
    for _ in range(3):
        q, qd = Q0 + 0.3 * jnp.asarray(RNG.normal(size=6)), jnp.asarray(RNG.normal(size=6))
        t = jnp.asarray(RNG.uniform(0.0, 3.0))
        lt, rs = terms(t, {"q": q, "qd": qd}), signals(t, q, qd)
        s = qd - rs.v
        np.testing.assert_allclose(lt.s, s, atol=1e-14)
        M, C = sd.mass_matrix(ROBOT, q), sd.coriolis_matrix(ROBOT, q, qd)
        damp = sd.damping_diagonal(ROBOT) + sd.actuator_gains(ROBOT) * ctrl.ks
        r = M @ (lt.qdd - rs.a) + C @ s + damp * s
        assert float(jnp.max(jnp.abs(r))) < 1e-11 * max(1.0, float(jnp.max(jnp.abs(M @ lt.qdd))))
        assert rs.J.shape == (3, 6) and rs.e.shape == (3,)


def test_adaptive_law_lyapunov_function_decreases_along_a_solve():
    """With the adaptation gains Â = A (the true actuator diagonal), V = ½ sᵀ M s + ½ Θ̃ᵀ Γ⁻¹ Θ̃
    has V̇ = −sᵀ(D + A K_s) s ≤ 0 (eqs. 6, 8 on eq. 1): V falls along the solve, and what it
    loses is the integral of sᵀ(D + A K_s) s (trapezoid rule on the save grid)."""
    gamma = 2.0
    ctrl = hj.AdaptiveController(ROBOT, lam=6.0, ks=5.0, gamma=gamma, theta0=0.05,
                                 adaptation_gains=np.asarray(sd.actuator_gains(ROBOT)))
    sc = hj.Scenario(plant=ROBOT, controller=ctrl, reference=_helix(), q0=Q0, qd0=jnp.zeros(6), t1=jnp.asarray(2.0))
    tr = hj.simulate(sc, hj.SolverConfig(n_save=401, rtol=1e-9, atol=1e-11))
    assert int(tr.status) == 0 and tr.x.shape == (401, 3)
    th = hj.theta(ROBOT)
    mass = jax.jit(jax.vmap(lambda q: sd.mass_matrix(ROBOT, q)))(tr.q)
    V = 0.5 * jnp.einsum("ti,tij,tj->t", tr.s, mass, tr.s) + 0.5 * jnp.sum((tr.controller_state - th) ** 2, -1) / gamma
    V = np.asarray(V)
    assert np.all(np.diff(V) <= 1e-7 * V[0]), V
    damp = np.asarray(sd.damping_diagonal(ROBOT) + sd.actuator_gains(ROBOT) * ctrl.ks)
    power = np.einsum("ti,i,ti->t", np.asarray(tr.s), damp, np.asarray(tr.s))
    dissipated = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(np.asarray(tr.t)))
    np.testing.assert_allclose(V[0] - V[-1], dissipated, rtol=2e-3)
    assert V[0] - V[-1] > 0.1 * V[0]


def test_tip_force_and_spherical_obstacle_in_3d():
    """A 3D tip force enters as Jᵀ F; a 2-vector force on a spatial robot is refused when traced.
    A sphere near a monitored point: ψ = −∇f lowers f (a descent direction), and the
    distances are those of the 3D points."""
    q = Q0
    J = sk.tip_jacobian(ROBOT, q)
    F = jnp.array([0.3, -1.2, 2.0])
    force = hj.StepForce(F, onset=0.0)
    Jl = [[J[c, j] for j in range(6)] for c in range(3)]
    np.testing.assert_allclose(jnp.stack(force.joint_forces(jnp.asarray(1.0), Jl, [1.0] * 6)), J.T @ F, rtol=1e-14)
    with pytest.raises(ValueError, match=r"tip force of shape \(2,\) on a task space of dimension 3"):
        hj.StepForce((1.0, 0.0), onset=0.0).joint_forces(jnp.asarray(1.0), Jl, [1.0] * 6)
    point = sk.link_point(ROBOT, q, 2, 0.5)
    ob = hj.ObstacleAvoidance(centers=[np.asarray(point) + np.array([0.1, 0.05, 0.0])], r=0.05, R=0.4,
                              points=[(2, 0.5), (3, 1.0)])
    np.testing.assert_allclose(ob.distances(ROBOT, q)[0, 0], np.hypot(0.1, 0.05), rtol=1e-13)
    psi = null_space_velocity((ob,), ROBOT, q)
    grad = jax.grad(lambda x: subtask_potential((ob,), ROBOT, x))(q)
    assert float(grad @ psi) < 0 and np.linalg.norm(np.asarray(psi)) > 0


def test_controller_gains_have_the_task_dimension():
    with pytest.raises(ValueError, match=r"controller\.lam: expected a scalar, a \(3,\) diagonal or a \(3, 3\) matrix"):
        hj.AdaptiveController(ROBOT, lam=np.eye(2))
    assert hj.RobustController(ROBOT).lam.shape == (3, 3) and hj.RobustController(hj.paper_robot()).lam.shape == (2, 2)
    with pytest.raises(TypeError, match="no closed-loop model for a str"):
        hj.loop_model("robot")
