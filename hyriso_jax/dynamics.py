"""Lagrangian dynamics ``M q̈ + C q̇ + D q̇ + K q + G = A p (+ Jᵀ F)`` (eq. 1).

Every mass is a point x_b(q) or a rigid rotation φ_b(q) (linear in q), so with the per-body
Jacobians J_b (static combinations of the per-link ones of :func:`~hyriso_jax.kinematics.chain_kinematics`):

* ``M = Σ m_b J_bᵀ J_b + Σ I_b j_bᵀ j_b`` (the Hessian of T in q̇),
* ``C(q, q̇) = Σ m_b J_bᵀ J̇_b``, the Christoffel-symbol form (``Ṁ − 2C`` is skew-symmetric);
  rotations about linear angles add none,
* ``G = −Σ m_b J_bᵀ g``.

A soft link with arc mass (``mass_model = "arc"``, :mod:`hyriso_jax.arc`) is a point body at the
arc's centroid plus the exact kinetic energy of the motion relative to it,
``½ m ωᵀ Q(θ) ω`` with ``ω = (φ̇, θ̇) = R q̇`` (R the link's static rows ``Bφ_i, Bθ_i``) and the
positive definite 2×2 ``Q(θ)`` (times L²).  It adds

* ``m Rᵀ Q(θ) R`` to M,
* its Christoffel symbols ``½ m [P θ̇ + (P q̇) bᵀ − b (P q̇)ᵀ]`` to C, with ``P = Rᵀ Q'(θ) R`` and
  ``b = Bθ_i`` (θ = b·q), and nothing to G (gravity acts on the centroid).

The ``*_unrolled`` functions work on lists of scalars (``hyriso_jax._unrolled``; what the closed
loop uses), the others return arrays.  The tests check these against the plain autodiff
definitions (Hessian of T, Christoffel symbols of M) and against an independent symbolic derivation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _unrolled as _u
from .kinematics import (
    ChainKinematics,
    arc_rates,
    body_angles,
    body_points,
    chain_kinematics,
    link_accelerations,
    point_jacobian,
    tip_jacobian,
)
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
    """``(n,)``: the diagonal of A (eq. 1), the gain a_g of each configuration variable's actuator group."""
    return robot.gains[np.array(robot.structure.var_group, dtype=int)]


def actuator_matrix(robot: Robot) -> Float[Array, "n n"]:
    """``(n, n)``: A = diag(a_g(j)), τ = A p (eq. 1)."""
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
    """``(n,)``: the diagonal of D (non-zero only on the bending variables)."""
    return _soft_diagonal(robot, "damping")


def stiffness_diagonal(robot: Robot) -> Float[Array, " n"]:
    """``(n,)``: the diagonal of K (non-zero only on the bending variables; stiffness about θ = 0)."""
    return _soft_diagonal(robot, "stiffness")


def damping_matrix(robot: Robot) -> Float[Array, "n n"]:
    """``(n, n)``: D = diag(:func:`damping_diagonal`) of eq. 1."""
    return jnp.diag(damping_diagonal(robot))


def stiffness_matrix(robot: Robot) -> Float[Array, "n n"]:
    """``(n, n)``: K = diag(:func:`stiffness_diagonal`) of eq. 1."""
    return jnp.diag(stiffness_diagonal(robot))


# --- energies --------------------------------------------------------------------------------


def kinetic_energy(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, ""]:
    """T = Σ ½ m_b ‖ẋ_b‖² + Σ ½ I_b φ̇_b² (+ Σ ½ m_i ωᵢᵀ Q(θᵢ) ωᵢ for arc-mass links)."""
    m, inertia = _masses(robot)
    _, xd = jax.jvp(lambda q_: body_points(robot, q_), (q,), (qd,))
    _, wd = jax.jvp(lambda q_: body_angles(robot, q_), (q,), (qd,))
    T = 0.5 * jnp.sum(m * jnp.sum(xd**2, -1)) + 0.5 * jnp.sum(inertia * wd**2)
    s = robot.structure
    if s.arc_links:
        m_arc = robot.values[np.array([s.mass_idx[i] for i in s.arc_links], dtype=int)]
        w, th, (pp, pt, tt) = arc_rates(robot, q, qd)
        T = T + 0.5 * jnp.sum(m_arc * (pp * w**2 + 2.0 * pt * w * th + tt * th**2))
    return T


def gravity_energy(robot: Robot, q: Float[Array, " n"]) -> Float[Array, ""]:
    """U_g = −Σ m_b gᵀ x_b."""
    m, _ = _masses(robot)
    return -jnp.sum(m * (body_points(robot, q) @ robot.gravity))


def potential_energy(robot: Robot, q: Float[Array, " n"]) -> Float[Array, ""]:
    """U = U_g + ½ qᵀ K q (elastic energy of the soft links)."""
    return gravity_energy(robot, q) + 0.5 * jnp.sum(stiffness_diagonal(robot) * q**2)


# --- matrices from the per-body structure ------------------------------------------------------
# Unrolled into scalars (``hyriso_jax._unrolled``): under vmap every entry is one (B,) vector.


def _body_accelerations(robot: Robot, link_acc: list) -> list:
    """Per point body ``[2]``: Σ_i w_bi (link acceleration)_i − g."""
    g = [robot.gravity[0], robot.gravity[1]]
    return [[_u.add(_u.lin(w, [la[c] for la in link_acc]), -g[c]) for c in range(2)] for w in robot.structure.body_weights]


def _point_bodies(robot: Robot, ck: ChainKinematics, *which: str) -> list:
    """Per point body: ``(k, m_b, J_b[, J̇_b])``, its parameter index, mass and ``[2][n]``
    Jacobian(s) (``which`` among ``"J"``, ``"Jdot"``; default ``"J"``)."""
    s = robot.structure
    which = which or ("J",)
    return [(k, robot.values[k], *(point_jacobian(ck, w, f) for f in which))
            for (_, _, k), w in zip(s.point_bodies, s.body_weights)]


def _arc_bodies(robot: Robot, ck: ChainKinematics) -> list:
    """Per arc-mass link: ``(k, m, R, Q, dQ, w)``: its mass's parameter index and value, its
    static rows ``R = (Bφ_i, Bθ_i)`` and ``(Q, dQ, w)`` of ``ck.arc``."""
    s = robot.structure
    Bphi, Bth, _ = s.chain_matrices
    return [(s.mass_idx[i], robot.values[s.mass_idx[i]], (Bphi[i], Bth[i]), *data)
            for i, data in zip(s.arc_links, ck.arc, strict=True)]


def _sym2(Q, x, y):
    """xᵀ Q y for the symmetric 2×2 ``Q = [Q_φφ, Q_φθ, Q_θθ]`` and 2-vectors x, y."""
    return _u.add(_u.mul(Q[0], _u.mul(x[0], y[0])), _u.mul(Q[1], _u.add(_u.mul(x[0], y[1]), _u.mul(x[1], y[0]))),
                  _u.mul(Q[2], _u.mul(x[1], y[1])))


def _sym2_vec(Q, x):
    """Q x for the symmetric 2×2 ``Q = [Q_φφ, Q_φθ, Q_θθ]`` and a 2-vector x."""
    return [_u.add(_u.mul(Q[0], x[0]), _u.mul(Q[1], x[1])), _u.add(_u.mul(Q[1], x[0]), _u.mul(Q[2], x[1]))]


def _arc_forces(R, Q, dQ, w, v, a) -> list:
    """``[n]``: the generalized force per unit mass of an arc's motion relative to its centroid,
    ``Rᵀ Q R a + ½ [Rᵀ Q'(R v) θ̇ + Rᵀ Q' ω (b·v) − b ωᵀ Q'(R v)]`` (M a + C v of its kinetic energy
    ``½ ωᵀ Q ω``, ω = R q̇ = ``w``, b = R's θ row); ``v = None`` or ``a = None`` drop those terms."""
    n = len(R[0])
    f = [_u.ZERO, _u.ZERO]  # in the link's (φ, θ) coordinates, then mapped by Rᵀ
    if a is not None:
        f = _sym2_vec(Q, [_u.lin(R[0], a), _u.lin(R[1], a)])
    out = [_u.ZERO] * n
    if v is not None:
        nu = [_u.lin(R[0], v), _u.lin(R[1], v)]
        dq_nu, dq_w = _sym2_vec(dQ, nu), _sym2_vec(dQ, w)
        f = [_u.add(f[c], _u.mul(0.5, _u.add(_u.mul(dq_nu[c], w[1]), _u.mul(dq_w[c], nu[1])))) for c in range(2)]
        out = [_u.mul(-0.5 * float(R[1][j]), _sym2(dQ, w, nu)) for j in range(n)]
    return [_u.add(out[j], _u.mul(float(R[0][j]), f[0]), _u.mul(float(R[1][j]), f[1])) for j in range(n)]


def mass_matrix_unrolled(robot: Robot, ck: ChainKinematics) -> list:
    """``[n][n]`` scalars: M = Σ m_b J_bᵀ J_b + Σ I_b j_bᵀ j_b (+ Σ m Rᵀ Q R for arc-mass links;
    symmetric; entries shared)."""
    s = robot.structure
    n = s.n_vars
    Bphi = s.chain_matrices[0]
    bodies = [(m, J) for _, m, J in _point_bodies(robot, ck)]
    arcs = [(R, [_u.mul(m, x) for x in Q]) for _, m, R, Q, _, _ in _arc_bodies(robot, ck)]  # (R, m Q)
    M = [[_u.ZERO] * n for _ in range(n)]
    for j in range(n):
        for k in range(j, n):
            terms = [_u.mul(m, _u.add(*(_u.mul(J[c][j], J[c][k]) for c in range(2)))) for m, J in bodies]
            terms += [_u.mul(float(Bphi[i, j] * Bphi[i, k]), robot.values[kk]) for i, kk in s.rotation_bodies]
            terms += [_sym2(mQ, (float(R[0][j]), float(R[1][j])), (float(R[0][k]), float(R[1][k]))) for R, mQ in arcs]
            M[j][k] = M[k][j] = _u.add(*terms)
    return M


def parameter_forces_unrolled(robot: Robot, ck: ChainKinematics, q: list, v: list | None, a: list | None) -> list:
    """``[n][n_params]``: W with ``W φ = M a + C(q, q̇) v + D v + K q + G`` (unscaled; one column
    per physical parameter: the generalized force of its body per unit of the parameter).

    Point mass b: ``J_bᵀ(J_b a + J̇_b v − g)``; inertia: ``j_bᵀ j_b a``; damping / stiffness: v / q
    on the bending row; an arc-mass link's mass adds its motion relative to the centroid
    (:func:`_arc_forces`).  ``ck`` holds the chain at (q, q̇) (q̇ enters C only through ``J̇``
    and the arc-mass links' rates); ``a = None`` or ``v = None`` drop those terms.
    """
    s = robot.structure
    n, n_params = s.n_vars, len(s.param_names)
    Bphi = s.chain_matrices[0]
    W = [[_u.ZERO] * n_params for _ in range(n)]
    acc = _body_accelerations(robot, link_accelerations(ck, v, a))
    for (k, _, J), ab in zip(_point_bodies(robot, ck), acc, strict=True):
        for j in range(n):
            W[j][k] = _u.add(W[j][k], _u.mul(J[0][j], ab[0]), _u.mul(J[1][j], ab[1]))
    if a is not None:
        for i, k in s.rotation_bodies:
            ra = _u.lin(Bphi[i], a)
            for j in range(n):
                W[j][k] = _u.add(W[j][k], _u.mul(float(Bphi[i, j]), ra))
    for k, _, R, Q, dQ, w in _arc_bodies(robot, ck):
        f = _arc_forces(R, Q, dQ, w, v, a)
        for j in range(n):
            W[j][k] = _u.add(W[j][k], f[j])
    for i in range(s.n_links):
        bv = s.bend_var[i]
        if s.damping_idx[i] >= 0 and v is not None:
            W[bv][s.damping_idx[i]] = _u.add(W[bv][s.damping_idx[i]], v[bv])
        if s.stiffness_idx[i] >= 0:
            W[bv][s.stiffness_idx[i]] = _u.add(W[bv][s.stiffness_idx[i]], q[bv])
    return W


def bias_unrolled(robot: Robot, ck: ChainKinematics, q: list, qd: list) -> list:
    """``[n]``: C(q, q̇) q̇ + D q̇ + K q + G (= W(q, q̇, q̇, 0) φ)."""
    W = parameter_forces_unrolled(robot, ck, q, qd, None)
    phi = _u.unstack(robot.values)
    return [_u.dot(row, phi) for row in W]


def parameter_forces(
    robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"], a: Float[Array, " n"]
) -> Float[Array, "n n_params"]:
    """W(q, q̇, v, a) of :func:`parameter_forces_unrolled` as an ``(n, n_params)`` array."""
    ck = chain_kinematics(robot, q, qd)
    return _u.stack(parameter_forces_unrolled(robot, ck, _u.unstack(q), _u.unstack(v), _u.unstack(a)), q[0])


def mass_matrix(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "n n"]:
    """``(n, n)``: M(q) of eq. 1, symmetric positive definite."""
    return _u.stack(mass_matrix_unrolled(robot, chain_kinematics(robot, q)), q[0])


def coriolis_matrix(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> Float[Array, "n n"]:
    """``(n, n)``: C(q, q̇) = Σ m_b J_bᵀ J̇_b of eq. 1 (+ the arc-mass links' terms of the module
    docstring), the Christoffel form (Ṁ − 2C skew-symmetric)."""
    s = robot.structure
    ck = chain_kinematics(robot, q, qd)
    n = s.n_vars
    C = [[_u.ZERO] * n for _ in range(n)]
    for _, m, J, Jd in _point_bodies(robot, ck, "J", "Jdot"):
        for j in range(n):
            for i in range(n):
                C[j][i] = _u.add(C[j][i], _u.mul(m, _u.add(_u.mul(J[0][j], Jd[0][i]), _u.mul(J[1][j], Jd[1][i]))))
    for _, m, R, _, dQ, w in _arc_bodies(robot, ck):
        for i in range(n):  # column i: the force per unit mass for v = e_i
            e = [1.0 if k == i else _u.ZERO for k in range(n)]
            col = _arc_forces(R, None, dQ, w, e, None)
            for j in range(n):
                C[j][i] = _u.add(C[j][i], _u.mul(m, col[j]))
    return _u.stack(C, q[0])


def gravity_vector(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " n"]:
    """``(n,)``: G(q) = ∂U_g/∂q = −Σ m_b J_bᵀ g of eq. 1."""
    s = robot.structure
    ck = chain_kinematics(robot, q)
    g = robot.gravity
    G = [_u.ZERO] * s.n_vars
    for _, m, J in _point_bodies(robot, ck):
        G = [_u.sub(G[j], _u.mul(m, _u.add(_u.mul(J[0][j], g[0]), _u.mul(J[1][j], g[1])))) for j in range(s.n_vars)]
    return _u.stack(G, q[0])


def dynamics_terms(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]):
    """``(M, C q̇ + D q̇ + K q + G)`` at (q, q̇), shapes ``(n, n)`` and ``(n,)``: the mass matrix
    and the bias force of eq. 1 (the unrolled closed-loop code path, stacked)."""
    ck = chain_kinematics(robot, q, qd)
    ql, qdl = _u.unstack(q), _u.unstack(qd)
    return _u.stack(mass_matrix_unrolled(robot, ck), q[0]), _u.stack(bias_unrolled(robot, ck, ql, qdl), q[0])


def inverse_dynamics(
    robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"], v: Float[Array, " n"], a: Float[Array, " n"]
) -> Float[Array, " n"]:
    """``(n,)``: M a + C(q, q̇) v + D v + K q + G (eq. 1, physical, unscaled) = W(q, q̇, v, a) φ."""
    return parameter_forces(robot, q, qd, v, a) @ robot.values


def forward_dynamics(
    robot: Robot,
    q: Float[Array, " n"],
    qd: Float[Array, " n"],
    p: Float[Array, " n"],
    force: Float[Array, " 2"] | None = None,
) -> Float[Array, " n"]:
    """``(n,)``: q̈ = M⁻¹(A p + Jᵀ F − C q̇ − D q̇ − K q − G) (eq. 1 solved for q̈), with an
    optional tip force F ``(2,)``."""
    M, bias = dynamics_terms(robot, q, qd)
    rhs = actuator_gains(robot) * p - bias
    if force is not None:
        rhs = rhs + tip_jacobian(robot, q).T @ force
    return solve_spd(M, rhs)


_UNROLL_MAX = 12  # up to this size the Cholesky solve is unrolled into scalar array ops


def solve_spd(M: Float[Array, "n n"], b: Float[Array, " n"]) -> Float[Array, " n"]:
    """``(n,)``: x with M x = b for a symmetric positive definite ``(n, n)`` M (Cholesky).

    Systems up to ``_UNROLL_MAX`` (the mass matrices here) use the unrolled Cholesky of
    :func:`hyriso_jax._unrolled.cholesky_solve`: under ``vmap`` this is one loop over the batch
    instead of a LAPACK call per member; larger ones ``jax.scipy.linalg.cho_solve``.
    """
    n = M.shape[-1]
    if n > _UNROLL_MAX:
        return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(M), b)
    Ml = [[M[i, j] for j in range(n)] for i in range(n)]
    return jnp.stack(solve_spd_unrolled(Ml, _u.unstack(b)))


def solve_spd_unrolled(M: list, b: list) -> list:
    """``[n]``: x with M x = b for ``[n][n]`` scalars M (SPD; lower triangle read) and ``[n]``
    scalars b: the unrolled Cholesky solve :func:`hyriso_jax._unrolled.cholesky_solve`."""
    return _u.cholesky_solve(M, b)
