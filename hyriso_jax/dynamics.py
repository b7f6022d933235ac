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


# Small contractions are written as broadcast multiply-sums: XLA fuses them into one loop, while
# its CPU dot/einsum path costs microseconds per call at these sizes (and more under vmap).


def _JtJ(w, J):
    """Σ_b w_b J_bᵀ J_b for J of shape (nb, 2, n) (or (nb, n) rows)."""
    if J.ndim == 2:
        return jnp.sum(w[:, None, None] * J[:, :, None] * J[:, None, :], axis=0)
    return jnp.sum(w[:, None, None, None] * J[:, :, :, None] * J[:, :, None, :], axis=(0, 1))


def _Jt_f(w, J, f):
    """Σ_b w_b J_bᵀ f_b for J (nb, 2, n) and f (nb, 2)."""
    return jnp.sum((w[:, None] * f)[:, :, None] * J, axis=(0, 1))


def _J_v(J, v):
    """J_b v for every body: (nb, 2, n), (n,) -> (nb, 2)."""
    return jnp.sum(J * v, axis=-1)


def _mass_matrix_from(robot: Robot, bk: BodyKinematics) -> Float[Array, "n n"]:
    m, inertia = _masses(robot)
    return _JtJ(m, bk.J) + _JtJ(inertia, bk.Jr)


def mass_matrix(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "n n"]:
    """M(q), symmetric positive definite."""
    bk = body_kinematics(robot, q, jnp.zeros_like(q))
    return _mass_matrix_from(robot, bk)


def coriolis_matrix(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, "n n"]:
    """C(q, q̇) = Σ m_b J_bᵀ J̇_b, the Christoffel form (Ṁ − 2C skew-symmetric)."""
    m, _ = _masses(robot)
    bk = body_kinematics(robot, q, qd)
    return jnp.sum(m[:, None, None, None] * bk.J[:, :, :, None] * bk.Jdot[:, :, None, :], axis=(0, 1))


def gravity_vector(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " n"]:
    """G(q) = ∂U_g/∂q = −Σ m_b J_bᵀ g."""
    m, _ = _masses(robot)
    bk = body_kinematics(robot, q, jnp.zeros_like(q))
    return -_Jt_f(m, bk.J, jnp.broadcast_to(robot.gravity, bk.x.shape))


def dynamics_terms(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"], bk: BodyKinematics | None = None):
    """``(M, C q̇ + D q̇ + K q + G)`` at (q, q̇): the mass matrix and the bias force.

    ``bk`` may be passed when the caller already has the body kinematics at (q, q̇).
    """
    if bk is None:
        bk = body_kinematics(robot, q, qd)
    m, _ = _masses(robot)
    M = _mass_matrix_from(robot, bk)
    acc = _J_v(bk.Jdot, qd) - robot.gravity  # ∂²x_b[q̇, q̇] − g
    bias = _Jt_f(m, bk.J, acc)
    bias = bias + damping_diagonal(robot) * qd + stiffness_diagonal(robot) * q
    return M, bias


def inverse_dynamics(
    robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"], a: Float[Array, " n"]
) -> Float[Array, " n"]:
    """M a + C(q, q̇) v + D v + K q + G (physical, unscaled)."""
    m, inertia = _masses(robot)
    bk = body_kinematics(robot, q, qd)
    acc = _J_v(bk.J, a) + _J_v(bk.Jdot, v) - robot.gravity
    out = _Jt_f(m, bk.J, acc) + jnp.sum((inertia * jnp.sum(bk.Jr * a, -1))[:, None] * bk.Jr, 0)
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


_UNROLL_MAX = 12  # up to this size the Cholesky solve is unrolled into scalar array ops


def solve_spd(M: Float[Array, "n n"], b: Float[Array, " n"]) -> Float[Array, " n"]:
    """Solve M x = b for a symmetric positive definite M (Cholesky).

    Small systems (the mass matrices here) use an unrolled Cholesky of fused element-wise
    operations: under ``vmap`` this is one loop over the batch instead of a LAPACK call per
    member.  A non-positive pivot gives NaN (caught by the solve's terminal event).
    """
    n = M.shape[-1]
    if n > _UNROLL_MAX:
        return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), b)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = M[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), jnp.zeros((), M.dtype))
        L[j][j] = jnp.sqrt(d)
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), jnp.zeros((), M.dtype))) * inv
    y = [None] * n
    for i in range(n):  # L y = b
        y[i] = (b[i] - sum((L[i][k] * y[k] for k in range(i)), jnp.zeros((), M.dtype))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):  # Lᵀ x = y
        x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), jnp.zeros((), M.dtype))) / L[i][i]
    return jnp.stack(x)
