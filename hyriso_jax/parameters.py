"""The scaled parameter vector Θ₂ and the regressor Y₂ (eq. 2 and eq. 5).

Scaled dynamics (eq. 2): ``M₀ q̈ + C₀ q̇ + D₀ q̇ + K₀ q + G₀ = p`` with ``M₀ = A⁻¹M`` etc.  Row j
is divided by the gain of the group of variable j, so each physical parameter φ enters as
``φ / a_g`` for every group g whose rows it reaches (``RobotStructure.theta_layout``).

Y₂ is the Jacobian of the scaled inverse dynamics with respect to Θ₂.  Because that function is
linear in the physical parameters and each parameter multiplies one body's contribution, its
columns are the per-body generalized forces (``J_bᵀ(J_b a + J̇_b v − g)`` for a point mass,
``j_bᵀ j_b a`` for an inertia, ``v_θ`` / ``q_θ`` for damping / stiffness), masked to the rows of
the column's group — computed from one forward pass and one nested jvp, not by differentiating
the whole model.  The tests check ``Y₂ Θ₂`` against ``A⁻¹(M a + C v + D v + K q + G)`` from the
plain autodiff definitions.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .kinematics import BodyKinematics, body_kinematics
from .robot import Robot, RobotStructure


def theta_names(robot: Robot) -> list[str]:
    """Names of the entries of Θ₂, e.g. ``"m3/a2"``."""
    return list(robot.structure.theta_names)


def theta(robot: Robot) -> Float[Array, " beta"]:
    """Θ₂ of ``robot``'s physical parameters (the map physical → Θ₂; a sampled plant gives its
    true Θ₂).  Works for a batch of robots (leading axes) too."""
    s = robot.structure
    k = np.array([k for k, _ in s.theta_layout], dtype=int)
    g = np.array([g for _, g in s.theta_layout], dtype=int)
    return robot.values[..., k] / robot.gains[..., g]


def _scatter(structure: RobotStructure):
    """Static 0/1 matrices mapping bodies to physical-parameter slots."""
    n_params = len(structure.param_names)
    Pp = np.zeros((len(structure.point_bodies), n_params))
    for b, (_, _, k) in enumerate(structure.point_bodies):
        Pp[b, k] = 1.0
    Pr = np.zeros((len(structure.rotation_bodies), n_params))
    for b, (_, k) in enumerate(structure.rotation_bodies):
        Pr[b, k] = 1.0
    Pd = np.zeros((structure.n_vars, n_params))  # damping: row θ_i → slot
    Pk = np.zeros((structure.n_vars, n_params))
    for i in range(structure.n_links):
        if structure.damping_idx[i] >= 0:
            Pd[structure.bend_var[i], structure.damping_idx[i]] = 1.0
        if structure.stiffness_idx[i] >= 0:
            Pk[structure.bend_var[i], structure.stiffness_idx[i]] = 1.0
    return Pp, Pr, Pd, Pk


def parameter_forces(
    robot: Robot,
    q: Float[Array, " n"],
    v: Float[Array, " n"],
    a: Float[Array, " n"],
    bk: BodyKinematics,
) -> Float[Array, "n n_params"]:
    """W with ``W φ = M a + C v + D v + K q + G`` (unscaled; one column per physical parameter).

    ``bk`` holds the body kinematics at (q, q̇) (q̇ enters C only through ``bk.Jdot``).
    """
    Pp, Pr, Pd, Pk = (jnp.asarray(P, q.dtype) for P in _scatter(robot.structure))
    # broadcast multiply-sums rather than dots: fused by XLA, fast at these sizes and under vmap
    acc = jnp.sum(bk.J * a, -1) + jnp.sum(bk.Jdot * v, -1) - robot.gravity  # (nb, 2)
    w_point = jnp.sum(bk.J * acc[:, :, None], axis=1).T  # (n, nb): J_bᵀ(J_b a + J̇_b v − g)
    w_rot = bk.Jr.T * jnp.sum(bk.Jr * a, -1)[None, :]  # (n, nr)
    out = jnp.sum(w_point[:, :, None] * Pp[None], 1) + v[:, None] * Pd + q[:, None] * Pk
    if Pr.shape[0]:
        out = out + jnp.sum(w_rot[:, :, None] * Pr[None], 1)
    return out


def regressor(
    robot: Robot,
    q: Float[Array, " n"],
    qd: Float[Array, " n"],
    v: Float[Array, " n"],
    a: Float[Array, " n"],
    bk: BodyKinematics | None = None,
) -> Float[Array, "n beta"]:
    """Y₂(q, q̇, v, a) with ``Y₂ Θ₂ = M₀ a + C₀(q, q̇) v + D₀ v + K₀ q + G₀`` (eq. 5)."""
    s = robot.structure
    if bk is None:
        bk = body_kinematics(robot, q, qd)
    W = parameter_forces(robot, q, v, a, bk)
    k = np.array([k for k, _ in s.theta_layout], dtype=int)
    g = np.array([g for _, g in s.theta_layout], dtype=int)
    mask = (np.array(s.var_group)[:, None] == g[None, :]).astype(float)  # rows of the column's group
    return W[:, k] * jnp.asarray(mask, q.dtype)
