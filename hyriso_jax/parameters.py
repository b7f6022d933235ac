"""The scaled parameter vector Θ₂ and the regressor Y₂ (eq. 2 and eq. 5).

Scaled dynamics (eq. 2): ``M₀ q̈ + C₀ q̇ + D₀ q̇ + K₀ q + G₀ = p`` with ``M₀ = A⁻¹M`` etc.  Row j
is divided by the gain of the group of variable j, so each physical parameter φ enters as
``φ / a_g`` for every group g whose rows it reaches (``RobotStructure.theta_layout``).

Y₂ is the Jacobian of the scaled inverse dynamics with respect to Θ₂.  Because that function is
linear in the physical parameters and each parameter multiplies one body's contribution, its
columns are the per-body generalized forces (``J_bᵀ(J_b a + J̇_b v − g)`` for a point mass,
``j_bᵀ j_b a`` for an inertia, ``v_θ`` / ``q_θ`` for damping / stiffness), masked to the rows of
the column's group — computed from the per-link derivatives of
:func:`~hyriso_jax.kinematics.chain_kinematics` (nested jvps of each link's two-argument chord
map), not by differentiating the whole model.  The tests check ``Y₂ Θ₂`` against ``A⁻¹(M a + C v + D v + K q + G)`` from the
plain autodiff definitions.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from . import _unrolled as _u
from .dynamics import parameter_forces_unrolled
from .kinematics import chain_kinematics
from .robot import Robot, RobotStructure, theta  # noqa: F401  (theta: Θ₂ of a robot, defined with it)


def theta_names(robot: Robot) -> list[str]:
    """The β names of the entries of Θ₂ (eq. 2), e.g. ``"m3/a2"`` (φ_k / a_g), in the order of :func:`theta`."""
    return list(robot.structure.theta_names)


def regressor_unrolled(structure: RobotStructure, W: list) -> list:
    """``[n][β]``: Y₂ from the parameter forces W (:func:`~hyriso_jax.dynamics.parameter_forces_unrolled`):
    column (φ_k, g) is W's column k on the rows of group g, structural zeros elsewhere."""
    return [[W[j][k] if structure.var_group[j] == g else _u.ZERO for k, g in structure.theta_layout]
            for j in range(structure.n_vars)]


def regressor_transpose_times(Y: list, r: list, like) -> Float[Array, " beta"]:
    """Y₂ᵀ r as a ``(β,)`` array, for unrolled ``[n][β]`` Y₂ and ``[n]`` r."""
    n, beta = len(Y), len(Y[0])
    return jnp.stack([_u.stack(_u.add(*(_u.mul(Y[j][k], r[j]) for j in range(n))), like) for k in range(beta)])


def regressor(
    robot: Robot,
    q: Float[Array, " n"],
    qd: Float[Array, " n"],
    v: Float[Array, " n"],
    a: Float[Array, " n"],
) -> Float[Array, "n beta"]:
    """``(n, β)``: Y₂(q, q̇, v, a) with ``Y₂ Θ₂ = M₀ a + C₀(q, q̇) v + D₀ v + K₀ q + G₀`` (eq. 5),
    columns in the order of ``structure.theta_layout``."""
    ck = chain_kinematics(robot, q, qd)
    W = parameter_forces_unrolled(robot, ck, _u.unstack(q), _u.unstack(v), _u.unstack(a))
    return _u.stack(regressor_unrolled(robot.structure, W), q[0])
