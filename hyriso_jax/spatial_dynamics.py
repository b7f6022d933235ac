"""Spatial Lagrangian dynamics ``M q̈ + C q̇ + D q̇ + K q + G = A p (+ Jᵀ F)`` (eq. 1 in 3D),
the parameter forces and the regressor Y₂ (eqs. 2 and 5).

Every mass is a point x_b(q) (motors, rigid centroids, soft chord centres, the end effector) or
a rigid link's rotation R_b(q) with the body-frame inertia ``diag(I, I, I_axial)``.  From one
nested forward-mode pass over the kinematics come the point Jacobians ``J_b = ∂x_b/∂q``, their
derivatives ``H_b = ∂²x_b/∂q²``, the body-frame angular Jacobians ``J_ω,b`` (column j:
``vee(R_bᵀ ∂_j R_b)``) and their derivatives; then

* ``M = Σ m_b J_bᵀ J_b + Σ J_ω,bᵀ diag(I, I, I_axial) J_ω,b`` (the Hessian of T in q̇),
* C from the Christoffel symbols ``C_ij = Σ_k ½ (∂_k M_ij + ∂_j M_ik − ∂_i M_jk) q̇_k``: for a
  point body they reduce to ``m_b J_bᵀ H_b[q̇, ·]``, for a rotational inertia they are formed from
  ``∂_k M`` of its term; so ``Ṁ − 2C`` is skew-symmetric,
* ``G = −Σ m_b J_bᵀ g``; D and K diagonal on the bending variables (θx and θy alike).

The dynamics are linear in the physical parameters φ (``SpatialRobot.values``): the parameter
forces W (column k: the generalized force of φ_k's bodies per unit value) give
``W φ = M a + C v + D v + K q + G``, and ``Y₂`` is W's column of φ_k on the rows of group g for
every Θ₂ entry (φ_k, g).  The tests check all of this against an independent derivation
(exponential-map kinematics, the Hessian of T, Christoffel sums index by index).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .dynamics import solve_spd
from .spatial_kinematics import body_points, body_rotations, tip_jacobian
from .spatial_robot import SpatialRobot


def _point_masses(robot: SpatialRobot) -> Float[Array, " nb"]:
    return robot.values[np.array([k for _, _, k in robot.structure.point_bodies], dtype=int)]


# body-frame inertia directions: I multiplies diag(1, 1, 0), I_axial diag(0, 0, 1)
_TRANSVERSE = np.diag([1.0, 1.0, 0.0])
_AXIAL = np.diag([0.0, 0.0, 1.0])


def _vee(Omega):
    """The vector ω of a skew ``[ω]×`` (last two axes)."""
    return jnp.stack([Omega[..., 2, 1], Omega[..., 0, 2], Omega[..., 1, 0]], axis=-1)


def _rotation_columns(robot: SpatialRobot) -> list[tuple[int, np.ndarray, int]]:
    """Per rotational inertia parameter: ``(rotation body index, body-frame direction E, param index)``."""
    out = []
    for b, (_, k_t, k_a) in enumerate(robot.structure.rotation_bodies):
        out.append((b, _TRANSVERSE, k_t))
        if k_a >= 0:
            out.append((b, _AXIAL, k_a))
    return out


def _positions(robot: SpatialRobot):
    return lambda q: (body_points(robot, q), body_rotations(robot, q))


def _angular(R, dR):
    """``vee(Rᵀ ∂_n R)`` per body, ``(nr, n, 3)``."""
    return _vee(jnp.einsum("bki,bkjn->bnij", R, dR))


def body_jacobians(robot: SpatialRobot, q: Float[Array, " n"]):
    """``(J, Jb)``: the point bodies' Jacobians ``(nb, 3, n)`` and the rigid links' body-frame
    angular Jacobians ``(nr, 3, n)`` (column j: ``vee(Rᵀ ∂_j R)``)."""
    f = _positions(robot)
    (_, R), (J, dR) = f(q), jax.jacfwd(f)(q)
    return J, jnp.swapaxes(_angular(R, dR), 1, 2)


class SecondOrder(NamedTuple):
    """The bodies' kinematic derivatives at one q that the dynamics are built from
    (:func:`second_order`): point Jacobians ``J`` ``(nb, 3, n)``, their derivatives
    ``H = ∂²x_b/∂q²`` ``(nb, 3, n, n)``, the rigid links' body-frame angular Jacobians ``Jb``
    ``(nr, 3, n)`` and their derivatives ``dJb`` ``(nr, 3, n, n)`` ([..., j, k] = ∂_k of column j)."""

    J: Float[Array, "nb 3 n"]
    H: Float[Array, "nb 3 n n"]
    Jb: Float[Array, "nr 3 n"]
    dJb: Float[Array, "nr 3 n n"]


def second_order(robot: SpatialRobot, q: Float[Array, " n"]) -> SecondOrder:
    """The :class:`SecondOrder` kinematics at q, from one nested forward-mode pass over the body
    positions and frames.  The dynamics functions take it as ``kinematics`` to share one pass
    (the closed loop's M and bias share one per evaluation of the vector field)."""
    f = _positions(robot)
    first = lambda q_: (jax.jacfwd(f)(q_),) * 2  # noqa: E731  (value as aux)
    (H, ddR), (J, dR) = jax.jacfwd(first, has_aux=True)(q)
    R = body_rotations(robot, q)
    Jb = _angular(R, dR)
    dJb = _vee(jnp.einsum("bkim,bkjn->bnmij", dR, dR) + jnp.einsum("bki,bkjnm->bnmij", R, ddR))
    return SecondOrder(J, H, jnp.swapaxes(Jb, 1, 2), jnp.moveaxis(dJb, -1, 1))


def _christoffel(dM, qd):
    """``C_ij = Σ_k ½ (∂_k M_ij + ∂_j M_ik − ∂_i M_jk) q̇_k`` for ``dM[..., i, j, k] = ∂_k M_ij``."""
    return 0.5 * (jnp.einsum("...ijk,k->...ij", dM, qd) + jnp.einsum("...ikj,k->...ij", dM, qd)
                  - jnp.einsum("...jki,k->...ij", dM, qd))


def _rotation_dM(E, Jb, dJb):
    """``dM[i, j, k] = ∂_k (J_bᵀ E J_b)_ij`` of one rotational inertia direction E."""
    return jnp.einsum("cik,cd,dj->ijk", dJb, E, Jb) + jnp.einsum("ci,cd,djk->ijk", Jb, E, dJb)


def _unit_terms(robot: SpatialRobot, q, qd, v, a, kinematics: SecondOrder | None = None):
    """``(n, n_params)`` per-parameter generalized forces of the inertial terms and gravity:
    column k is ``M_k a + C_k(q̇) v + G_k`` for the bodies of parameter k at unit value.

    A point body gives ``J_bᵀ(J_b a + H_b[q̇, v] − g)`` (its Christoffel term is ``J_bᵀ H_b[q̇, v]``);
    a rotational inertia with body-frame direction E gives ``M_E a + C_E(q̇) v``,
    ``M_E = J_bᵀ E J_b``, C_E the Christoffel symbols of M_E."""
    s = robot.structure
    J, H, Jb, dJb = second_order(robot, q) if kinematics is None else kinematics
    acc = jnp.einsum("bcn,n->bc", J, a) + jnp.einsum("bcnm,n,m->bc", H, qd, v) - robot.gravity
    point = jnp.einsum("bcn,bc->bn", J, acc)  # (nb, n)
    W = jnp.zeros((s.n_vars, len(s.param_names)), q.dtype)
    W = W.at[:, np.array([k for _, _, k in s.point_bodies], dtype=int)].add(point.T)
    for b, E, k in _rotation_columns(robot):
        E = jnp.asarray(E, q.dtype)
        W = W.at[:, k].add(Jb[b].T @ E @ Jb[b] @ a + _christoffel(_rotation_dM(E, Jb[b], dJb[b]), qd) @ v)
    return W


def parameter_forces(robot: SpatialRobot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"],
                     a: Float[Array, " n"], kinematics: SecondOrder | None = None) -> Float[Array, "n n_params"]:
    """``(n, n_params)``: W with ``W φ = M a + C(q, q̇) v + D v + K q + G`` (the dynamics are linear
    in φ; one column per physical parameter: the generalized force of its bodies per unit value).
    ``kinematics``: :func:`second_order` at q, if already computed."""
    s = robot.structure
    W = _unit_terms(robot, q, qd, v, a, kinematics)
    for i in range(s.n_links):
        bv = np.array(s.bend_var[i], dtype=int)
        if s.damping_idx[i] >= 0:
            W = W.at[bv, s.damping_idx[i]].add(v[bv])
        if s.stiffness_idx[i] >= 0:
            W = W.at[bv, s.stiffness_idx[i]].add(q[bv])
    return W


def mass_matrix(robot: SpatialRobot, q: Float[Array, " n"], kinematics: SecondOrder | None = None) -> Float[Array, "n n"]:
    """``(n, n)``: M(q), symmetric positive semi-definite (definite when every motion of q moves
    mass).  ``kinematics``: :func:`second_order` at q, if already computed (only its J and Jb are used)."""
    J, Jb = body_jacobians(robot, q) if kinematics is None else (kinematics.J, kinematics.Jb)
    M = jnp.einsum("b,bci,bcj->ij", _point_masses(robot), J, J)
    for b, E, k in _rotation_columns(robot):
        M = M + robot.values[k] * (Jb[b].T @ jnp.asarray(E, q.dtype) @ Jb[b])
    return M


def coriolis_matrix(robot: SpatialRobot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, "n n"]:
    """``(n, n)``: C(q, q̇) from the Christoffel symbols of M (``Ṁ − 2C`` skew-symmetric): a point
    body's are ``m J_bᵀ H_b[q̇, ·]``, a rotational inertia's those of its ``M_E``."""
    J, H, Jb, dJb = second_order(robot, q)
    C = jnp.einsum("b,bcn,bcjm,j->nm", _point_masses(robot), J, H, qd)
    for b, E, k in _rotation_columns(robot):
        C = C + robot.values[k] * _christoffel(_rotation_dM(jnp.asarray(E, q.dtype), Jb[b], dJb[b]), qd)
    return C


def gravity_vector(robot: SpatialRobot, q: Float[Array, " n"]) -> Float[Array, " n"]:
    """``(n,)``: G(q) = ∂U_g/∂q = −Σ m_b J_bᵀ g."""
    J, _ = body_jacobians(robot, q)
    return -jnp.einsum("b,bci,c->i", _point_masses(robot), J, robot.gravity)


def _soft_diagonal(robot: SpatialRobot, which: str) -> Float[Array, " n"]:
    s = robot.structure
    idx = s.damping_idx if which == "damping" else s.stiffness_idx
    out = jnp.zeros(s.n_vars, robot.values.dtype)
    for i in range(s.n_links):
        if idx[i] >= 0:
            out = out.at[np.array(s.bend_var[i])].set(robot.values[idx[i]])
    return out


def damping_diagonal(robot: SpatialRobot) -> Float[Array, " n"]:
    """``(n,)``: the diagonal of D (the soft segments' damping on θx and θy)."""
    return _soft_diagonal(robot, "damping")


def stiffness_diagonal(robot: SpatialRobot) -> Float[Array, " n"]:
    """``(n,)``: the diagonal of K (the soft segments' stiffness on θx and θy, about zero bending)."""
    return _soft_diagonal(robot, "stiffness")


def actuator_gains(robot: SpatialRobot) -> Float[Array, " n"]:
    """``(n,)``: the diagonal of A, the gain of each variable's actuator group."""
    return robot.gains[np.array(robot.structure.var_group, dtype=int)]


def kinetic_energy(robot: SpatialRobot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, ""]:
    """T = Σ ½ m_b ‖ẋ_b‖² + Σ ½ ω_bᵀ diag(I, I, I_axial) ω_b (ω_b the body-frame angular
    velocity ``vee(Rᵀ Ṙ)``), from the bodies' velocities (not from M)."""
    (_, R), (xd, Rd) = jax.jvp(_positions(robot), (q,), (qd,))
    T = 0.5 * jnp.sum(_point_masses(robot) * jnp.sum(xd**2, -1))
    if robot.structure.rotation_bodies:
        w = _vee(jnp.swapaxes(R, 1, 2) @ Rd)
        for b, E, k in _rotation_columns(robot):
            T = T + 0.5 * robot.values[k] * (w[b] @ jnp.asarray(E, q.dtype) @ w[b])
    return T


def potential_energy(robot: SpatialRobot, q: Float[Array, " n"]) -> Float[Array, ""]:
    """U = −Σ m_b gᵀ x_b + ½ qᵀ K q."""
    U_g = -jnp.sum(_point_masses(robot) * (body_points(robot, q) @ robot.gravity))
    return U_g + 0.5 * jnp.sum(stiffness_diagonal(robot) * q**2)


def inverse_dynamics(robot: SpatialRobot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"],
                     a: Float[Array, " n"], kinematics: SecondOrder | None = None) -> Float[Array, " n"]:
    """``(n,)``: M a + C(q, q̇) v + D v + K q + G (physical, unscaled) = W(q, q̇, v, a) φ."""
    return parameter_forces(robot, q, qd, v, a, kinematics) @ robot.values


def spatial_regressor(robot: SpatialRobot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"],
                      a: Float[Array, " n"]) -> Float[Array, "n beta"]:
    """``(n, β)``: Y₂(q, q̇, v, a) with ``Y₂ Θ₂ = M₀ a + C₀ v + D₀ v + K₀ q + G₀`` (eq. 5),
    columns in the order of ``structure.theta_layout`` (Θ₂: :func:`~hyriso_jax.robot.theta`)."""
    s = robot.structure
    W = parameter_forces(robot, q, qd, v, a)
    k = np.array([k for k, _ in s.theta_layout], dtype=int)
    mask = np.array([[float(s.var_group[j] == g) for _, g in s.theta_layout] for j in range(s.n_vars)])
    return W[:, k] * jnp.asarray(mask, W.dtype)


def forward_dynamics(robot: SpatialRobot, q: Float[Array, " n"], qd: Float[Array, " n"], p: Float[Array, " n"],
                     force: Float[Array, " 3"] | None = None) -> Float[Array, " n"]:
    """``(n,)``: q̈ = M⁻¹(A p + Jᵀ F − C q̇ − D q̇ − K q − G), with an optional tip force F ``(3,)``."""
    M = mass_matrix(robot, q)
    bias = inverse_dynamics(robot, q, qd, qd, jnp.zeros_like(q))
    rhs = actuator_gains(robot) * p - bias
    if force is not None:
        rhs = rhs + tip_jacobian(robot, q).T @ force
    return solve_spd(M, rhs)
