"""Lagrangian dynamics ``M q̈ + C q̇ + D q̇ + K q + G = A p (+ Jᵀ F)`` (eq. 1).

Every mass is a point x_b(q) or a rigid rotation φ_b(q) (linear in q), so with the per-body
Jacobians J_b of :func:`~hyriso_jax.kinematics.body_kinematics`:

* ``M = Σ m_b J_bᵀ J_b + Σ I_b j_bᵀ j_b`` (the Hessian of T in q̇),
* ``C(q, q̇) = Σ m_b J_bᵀ J̇_b``, the Christoffel-symbol form (``Ṁ − 2C`` is skew-symmetric);
  rotations about linear angles add none,
* ``G = −Σ m_b J_bᵀ g``.

The tests check these against the plain autodiff definitions (Hessian of T, Christoffel symbols
of M) and against an independent symbolic derivation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .kinematics import BodyKinematics, body_angles, body_kinematics, body_points, tip_jacobian
from .robot import Robot


def _masses(robot: Robot):
    s = robot.structure
    m = robot.values[np.array([k for _, _, k in s.point_bodies], dtype=int)]
    if s.rotation_bodies:
        inertia = robot.values[np.array([k for _, k in s.rotation_bodies], dtype=int)]
    else:
        inertia = jnp.zeros((0,), robot.values.dtype)
    return m, inertia


def actuator_gains(robot: Robot) -> Float[Array, " n"]:
    """The diagonal of A: the gain of each configuration variable's actuator group."""
    return robot.gains[np.array(robot.structure.var_group, dtype=int)]


def actuator_matrix(robot: Robot) -> Float[Array, "n n"]:
    """A = diag(a_g(j)), τ = A p."""
    return jnp.diag(actuator_gains(robot))


def _soft_diagonal(robot: Robot, which: str) -> Float[Array, " n"]:
    s = robot.structure
    idx = s.damping_idx if which == "damping" else s.stiffness_idx
    out = jnp.zeros(s.n_vars, robot.values.dtype)
    for i in range(s.n_links):
        if idx[i] >= 0:
            out = out.at[s.bend_var[i]].set(robot.values[idx[i]])
    return out


def damping_diagonal(robot: Robot) -> Float[Array, " n"]:
    """Diagonal of D (non-zero only on the bending variables)."""
    return _soft_diagonal(robot, "damping")


def stiffness_diagonal(robot: Robot) -> Float[Array, " n"]:
    """Diagonal of K (non-zero only on the bending variables; stiffness about θ = 0)."""
    return _soft_diagonal(robot, "stiffness")


def damping_matrix(robot: Robot) -> Float[Array, "n n"]:
    return jnp.diag(damping_diagonal(robot))


def stiffness_matrix(robot: Robot) -> Float[Array, "n n"]:
    return jnp.diag(stiffness_diagonal(robot))


# --- energies --------------------------------------------------------------------------------


def kinetic_energy(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, ""]:
    """T = Σ ½ m_b ‖ẋ_b‖² + Σ ½ I_b φ̇_b²."""
    m, inertia = _masses(robot)
    _, xd = jax.jvp(lambda q_: body_points(robot, q_), (q,), (qd,))
    _, wd = jax.jvp(lambda q_: body_angles(robot, q_), (q,), (qd,))
    return 0.5 * jnp.sum(m * jnp.sum(xd**2, -1)) + 0.5 * jnp.sum(inertia * wd**2)


def gravity_energy(robot: Robot, q: Float[Array, " n"]) -> Float[Array, ""]:
    """U_g = −Σ m_b gᵀ x_b."""
    m, _ = _masses(robot)
    return -jnp.sum(m * (body_points(robot, q) @ robot.gravity))


def potential_energy(robot: Robot, q: Float[Array, " n"]) -> Float[Array, ""]:
    """U = U_g + ½ qᵀ K q (elastic energy of the soft links)."""
    return gravity_energy(robot, q) + 0.5 * jnp.sum(stiffness_diagonal(robot) * q**2)


# --- matrices from the per-body structure ------------------------------------------------------


def _mass_matrix_from(robot: Robot, bk: BodyKinematics) -> Float[Array, "n n"]:
    m, inertia = _masses(robot)
    M = jnp.einsum("b,bia,bic->ac", m, bk.J, bk.J)
    return M + jnp.einsum("b,ba,bc->ac", inertia, bk.Jr, bk.Jr)


def mass_matrix(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "n n"]:
    """M(q), symmetric positive definite."""
    bk = body_kinematics(robot, q, jnp.zeros_like(q))
    return _mass_matrix_from(robot, bk)


def coriolis_matrix(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, "n n"]:
    """C(q, q̇) = Σ m_b J_bᵀ J̇_b, the Christoffel form (Ṁ − 2C skew-symmetric)."""
    m, _ = _masses(robot)
    bk = body_kinematics(robot, q, qd)
    return jnp.einsum("b,bia,bic->ac", m, bk.J, bk.Jdot)


def gravity_vector(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " n"]:
    """G(q) = ∂U_g/∂q = −Σ m_b J_bᵀ g."""
    m, _ = _masses(robot)
    bk = body_kinematics(robot, q, jnp.zeros_like(q))
    return -jnp.einsum("b,bia,i->a", m, bk.J, robot.gravity)


def dynamics_terms(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"], bk: BodyKinematics | None = None):
    """``(M, C q̇ + D q̇ + K q + G)`` at (q, q̇): the mass matrix and the bias force.

    ``bk`` may be passed when the caller already has the body kinematics at (q, q̇).
    """
    if bk is None:
        bk = body_kinematics(robot, q, qd)
    m, _ = _masses(robot)
    M = _mass_matrix_from(robot, bk)
    acc = jnp.einsum("bic,c->bi", bk.Jdot, qd) - robot.gravity  # ∂²x_b[q̇, q̇] − g
    bias = jnp.einsum("b,bia,bi->a", m, bk.J, acc)
    bias = bias + damping_diagonal(robot) * qd + stiffness_diagonal(robot) * q
    return M, bias


def inverse_dynamics(
    robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"], a: Float[Array, " n"]
) -> Float[Array, " n"]:
    """M a + C(q, q̇) v + D v + K q + G (physical, unscaled)."""
    m, inertia = _masses(robot)
    bk = body_kinematics(robot, q, qd)
    acc = jnp.einsum("bia,a->bi", bk.J, a) + jnp.einsum("bic,c->bi", bk.Jdot, v) - robot.gravity
    out = jnp.einsum("b,bia,bi->a", m, bk.J, acc) + jnp.einsum("b,ba,b->a", inertia, bk.Jr, bk.Jr @ a)
    return out + damping_diagonal(robot) * v + stiffness_diagonal(robot) * q


def forward_dynamics(
    robot: Robot,
    q: Float[Array, " n"],
    qd: Float[Array, " n"],
    p: Float[Array, " n"],
    force: Float[Array, " 2"] | None = None,
) -> Float[Array, " n"]:
    """q̈ = M⁻¹(A p + Jᵀ F − C q̇ − D q̇ − K q − G), with an optional tip force F."""
    M, bias = dynamics_terms(robot, q, qd)
    rhs = actuator_gains(robot) * p - bias
    if force is not None:
        rhs = rhs + tip_jacobian(robot, q).T @ force
    return solve_spd(M, rhs)


def solve_spd(M: Float[Array, "n n"], b: Float[Array, " n"]) -> Float[Array, " n"]:
    """Solve M x = b for a small symmetric positive definite M (Cholesky)."""
    c = jax.scipy.linalg.cho_factor(M)
    return jax.scipy.linalg.cho_solve(c, b)
