"""Planar forward kinematics: points on links, orientations, the tip h(q), Jacobians.

Convention: an absolute orientation φ points along ``[sin φ, cos φ]`` (zero = +y, positive turns
toward +x).  A soft link of length L bending by θ has chord length ``L·S(θ)`` with
``S(θ) = sin(θ/2)/(θ/2)`` along ``φ + θ/2``; its point at arc fraction σ is the tip formula with
``L → σL``, ``θ → σθ``.  Everything is smooth at θ = 0 (``S`` switches to its Taylor series
there, over a wider range in float32), so first and second derivatives stay finite and continuous.

A soft link with arc mass (``mass_model = "arc"``) has its mass at the arc's centroid, the point
``L H(θ) n(φ + θ/2)`` from its chord centre (n ⊥ the chord; :mod:`hyriso_jax.arc`), plus the
kinetic energy of its motion relative to the centroid.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _unrolled as _u
from . import arc as _arc
from ._arc_distance import arc_distance_squared
from .robot import Robot

# |x| below which S(x) uses its Taylor series: 0.1 in float64 (truncation error < 1e-20); 1.0 in
# float32 (truncation < 3e-11), since the direct form's derivatives cancel (S'' loses ~ε/x⁴:
# 3e-5 absolute at x = 0.1 in float32, 4e-7 above x = 1)
_SERIES_BELOW = 0.1
_SERIES_BELOW_SINGLE = 1.0


def chord_factor(x: Float[Array, "..."]) -> Float[Array, "..."]:
    """``S(x) = sin(x/2)/(x/2)``, smooth with exact derivatives of every order at ``x = 0``
    (its Taylor series below |x| = 0.1, in float32 below |x| = 1)."""
    x2 = x * x
    double = jnp.finfo(jnp.result_type(x)).bits >= 64
    small = jnp.abs(x) < (_SERIES_BELOW if double else _SERIES_BELOW_SINGLE)
    # 1 - x²/24 + x⁴/1920 - x⁶/322560 + x⁸/92897280  (sin(y)/y with y = x/2)
    series = 1.0 + x2 * (-1.0 / 24 + x2 * (1.0 / 1920 + x2 * (-1.0 / 322560 + x2 * (1.0 / 92897280))))
    safe = jnp.where(small, 1.0, x)  # double-where: no 0/0 in the unused branch's derivative
    direct = _u.sincos(safe / 2)[0] / (safe / 2)
    return jnp.where(small, series, direct)


def _matvec(A, x):
    """A @ x for a small constant A as a fused multiply-sum (XLA's CPU dot is slow at this size)."""
    return jnp.sum(jnp.asarray(A, x.dtype) * x, axis=-1)


def _direction(phi):
    return jnp.stack([jnp.sin(phi), jnp.cos(phi)], axis=-1)


class Frames(NamedTuple):
    """Base point and base orientation (after the joint) of every link, and the bending angles."""

    base: Float[Array, "n_links 2"]
    phi: Float[Array, " n_links"]
    bend: Float[Array, " n_links"]  # θ for soft links, 0 for rigid ones
    tip: Float[Array, " 2"]
    segments: Float[Array, "n_links 2"]  # chord vector of every link (tip − base)


def link_frames(robot: Robot, q: Float[Array, " n"]) -> Frames:
    """The whole chain at once, vectorized over links (a handful of array operations).

    Each link contributes its chord vector ``ℓ_i [sin ψ_i, cos ψ_i]`` with ``ψ_i = φ_i + θ_i/2``
    and ``ℓ_i = L_i S(θ_i)`` (soft) or ``ψ_i = φ_i``, ``ℓ_i = L_i`` (rigid); bases are the
    exclusive cumulative sums of the chord vectors.
    """
    Bphi, Bth, soft = robot.structure.chain_matrices
    phi = _matvec(Bphi, q)
    bend = _matvec(Bth, q)
    soft = jnp.asarray(soft, q.dtype)
    psi = phi + 0.5 * soft * bend
    ell = robot.lengths * jnp.where(soft > 0, chord_factor(bend), 1.0)
    seg = ell[:, None] * _direction(psi)
    csum = jnp.cumsum(seg, axis=0)
    base = csum - seg
    return Frames(base, phi, bend, csum[-1], seg)


def _point_on(robot: Robot, link: int, base, phi, theta, sigma):
    """Point at arc fraction σ of ``link`` and its orientation there."""
    L = robot.lengths[link]
    if robot.structure.kinds[link] == "rigid":
        return base + sigma * L * _direction(phi), phi
    st = sigma * theta
    return base + sigma * L * chord_factor(st) * _direction(phi + st / 2), phi + st


def link_point(robot: Robot, q: Float[Array, " n"], link: int, sigma: float | Float[Array, ""]) -> Float[Array, " 2"]:
    """Position of the point at arc fraction ``sigma`` ∈ [0, 1] of ``link`` (static index)."""
    f = link_frames(robot, q)
    return _point_on(robot, link, f.base[link], f.phi[link], f.bend[link], sigma)[0]


def link_orientation(robot: Robot, q: Float[Array, " n"], link: int, sigma: float = 1.0) -> Float[Array, ""]:
    """Absolute orientation at arc fraction ``sigma`` of ``link``."""
    f = link_frames(robot, q)
    return _point_on(robot, link, f.base[link], f.phi[link], f.bend[link], sigma)[1]


def link_points(robot: Robot, q: Float[Array, " n"], links: tuple[int, ...], sigmas: Float[Array, " k"]) -> Float[Array, "k 2"]:
    """``(k, 2)``: several points at once: ``links`` static, ``sigmas`` an array (leaf) of arc fractions."""
    f = link_frames(robot, q)
    idx = np.asarray(links, dtype=int)
    soft = jnp.asarray(robot.structure.chain_matrices[2][idx], q.dtype)
    st = sigmas * f.bend[idx]
    ell = sigmas * robot.lengths[idx] * jnp.where(soft > 0, chord_factor(st), 1.0)
    return f.base[idx] + ell[:, None] * _direction(f.phi[idx] + 0.5 * soft * st)


def link_distances(robot: Robot, q: Float[Array, " n"], points: Float[Array, "m 2"]) -> Float[Array, "n_links m"]:
    """``(n_links, m)``: the distance from each point to each whole link, in closed form.

    A link is its centreline: a rigid link the segment from its base to its tip, a soft link the
    constant-curvature arc σ ↦ (point at arc fraction σ), σ ∈ [0, 1], of the conventions (a
    segment at θ = 0).  A rigid link's distance is that to the projection onto its segment.

    A soft link, mirrored if need be so that it bends by θ ≥ 0, in the frame of its base with
    tangent t = [sin φ, cos φ] and the normal n toward which it bends: the in-plane arc distance
    (``hyriso_jax._arc_distance.arc_distance_squared``) where the circle's nearest point lies
    on the arc, else the smaller distance to the base and the tip.  Exact to rounding for any
    bending, and regular at θ = 0.  Not meant for differentiation (the
    metrics use it).
    """
    f = link_frames(robot, q)
    soft = np.asarray(robot.structure.chain_matrices[2]) > 0
    rigid_i, soft_i = np.flatnonzero(~soft), np.flatnonzero(soft)
    sn, cs = jnp.sin(f.phi)[:, None], jnp.cos(f.phi)[:, None]
    rel = points[None, :, :] - f.base[:, None, :]  # (n_links, m, 2)
    a = rel[..., 0] * sn + rel[..., 1] * cs
    b = rel[..., 0] * cs - rel[..., 1] * sn
    L = robot.lengths[:, None]
    ar, Lr = a[rigid_i], L[rigid_i]
    d_rigid = (ar - jnp.clip(ar, 0.0, Lr)) ** 2 + b[rigid_i] ** 2
    a, L, rel = a[soft_i], L[soft_i], rel[soft_i]
    th = f.bend[soft_i][:, None]
    b = jnp.where(th < 0, -b[soft_i], b[soft_i])  # mirrored: bending toward +b
    th = jnp.abs(th)
    d_circle, on_arc = arc_distance_squared(a, b, th, L)
    tip = (f.base + f.segments)[soft_i]
    d_ends = jnp.minimum(jnp.sum(rel**2, axis=-1), jnp.sum((points[None, :, :] - tip[:, None, :]) ** 2, axis=-1))
    d_soft = jnp.where(on_arc, d_circle, d_ends)
    order = np.argsort(np.concatenate([rigid_i, soft_i]))  # back to link order
    return jnp.sqrt(jnp.concatenate([d_rigid, d_soft])[order])


def _arc_bulge(L, phi, theta):
    """The centroid of an arc-mass soft link relative to its chord centre, ``L H(θ) n(φ + θ/2)``
    with ``n(ψ) = [cos ψ, −sin ψ]`` (:mod:`hyriso_jax.arc`), per component; broadcasts."""
    h = L * _arc.centroid_offset_factor(theta)
    sn, cs = _u.sincos(phi + 0.5 * theta)
    return h * cs, -h * sn


def tip_position(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " 2"]:
    """``(2,)``: the task-space tip position X = h(q)."""
    return link_frames(robot, q).tip


def tip_jacobian(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "2 n"]:
    """``(2, n)``: J(q) = ∂h/∂q (forward-mode autodiff, per link; see :func:`chain_kinematics`)."""
    ck = chain_kinematics(robot, q)
    return _u.stack(point_jacobian(ck, np.ones(robot.structure.n_links)), q[0])


def body_points(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "nb 2"]:
    """Positions of the point masses, in the order of ``structure.point_bodies``.

    Rigid links: centroid; soft links: centre of the chord (augmented formulation), or the arc's
    centroid (arc mass); motors: the base point of their link; end effector: the tip.  All are
    fixed combinations of the links' chord vectors and the arc-mass links' centroid offsets from
    their chord centres (``structure.body_weights``).
    """
    s = robot.structure
    W = jnp.asarray(s.body_weights, q.dtype)
    f = link_frames(robot, q)
    cols = f.segments
    if s.arc_links:
        idx = np.asarray(s.arc_links, dtype=int)
        cols = jnp.concatenate([cols, jnp.stack(_arc_bulge(robot.lengths[idx], f.phi[idx], f.bend[idx]), -1)])
    return jnp.sum(W[:, :, None] * cols[None], axis=1)


def arc_rates(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]):
    """``(φ̇, θ̇, Q)`` of the arc-mass links (``structure.arc_links``): their base orientation and
    bending rates ``(k,)`` and ``Q = (Q_φφ, Q_φθ, Q_θθ)`` of :func:`hyriso_jax.arc.inertia_factors`
    times L², each ``(k,)``: the relative kinetic energy is ``½ Σ m (Q_φφ φ̇² + 2 Q_φθ φ̇θ̇ + Q_θθ θ̇²)``."""
    s = robot.structure
    idx = np.asarray(s.arc_links, dtype=int)
    Bphi, Bth, _ = s.chain_matrices
    L2 = robot.lengths[idx] ** 2
    Q = tuple(L2 * x for x in _arc.inertia_factors(_matvec(Bth[idx], q)))
    return _matvec(Bphi[idx], qd), _matvec(Bth[idx], qd), Q


def body_angles(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " nr"]:
    """Absolute orientations of the rigid links that carry a rotational inertia."""
    s = robot.structure
    if not s.rotation_bodies:
        return jnp.zeros((0,), q.dtype)
    Bphi = s.chain_matrices[0][[i for i, _ in s.rotation_bodies]]
    return _matvec(Bphi, q)


# --- the chain's derivatives, per link ---------------------------------------------------------


class ChainKinematics(NamedTuple):
    """Per-link kinematics at (q, q̇), unrolled into scalars (see ``hyriso_jax._unrolled``).

    A link's chord vector ``seg_i = g_i(φ_i, θ_i)`` depends on q only through its base orientation
    φ_i = Bφ_i·q and bending θ_i = Bθ_i·q (static linear maps, ``structure.chain_matrices``), so
    ``∂seg_i/∂q_j = Bφ_ij ∂g_i/∂φ + Bθ_ij ∂g_i/∂θ``.  The partials of the two-argument g_i and
    their time derivatives along q̇ come from nested ``jax.jvp`` s of g_i alone, and every point
    x = Σ_i w_i seg_i of the chain is a static combination: the whole model's derivatives cost a
    few scalar operations per link.

    ``seg[i][c]``, ``J[i][c][j]`` = ∂seg_i,c/∂q_j and ``Jdot[i][c][j]`` (its time derivative along
    q̇; all ``ZERO`` when q̇ was not given); structural zeros are ``ZERO``.  The first ``n_links``
    columns are the chord vectors; then come the arc-mass links' (``structure.arc_links``)
    centroid offsets from their chord centres, which the arc bodies of ``structure.body_weights``
    use.

    ``arc`` holds per arc-mass link ``(Q, dQ, w)``: ``Q = [Q_φφ, Q_φθ, Q_θθ]`` of
    :func:`hyriso_jax.arc.inertia_factors` times L², ``dQ`` their derivatives in θ, and
    ``w = [φ̇, θ̇]`` (``dQ`` and ``w`` are ``ZERO`` when q̇ was not given); empty without
    arc-mass links.
    """

    seg: list
    J: list
    Jdot: list
    arc: tuple = ()


def _segment_fn(L, soft: bool):
    if soft:
        def g(phi, th):
            ell = L * chord_factor(th)
            sn, cs = _u.sincos(phi + 0.5 * th)
            return ell * sn, ell * cs
    else:
        def g(phi):
            sn, cs = _u.sincos(phi)
            return L * sn, L * cs
    return g


def _bulge_fn(L):
    def g(phi, th):
        return _arc_bulge(L, phi, th)
    return g


def _column(g, rows, q, qd, like):
    """``(value, J, Jdot)`` of a column ``g(B·q)`` of the chain (a link's chord vector, or an arc
    centroid offset) for the static rows ``B = rows`` (∂(φ[, θ])/∂q): nested jvps of g alone."""
    n = len(q)
    one, zero = jnp.ones((), like.dtype), jnp.zeros((), like.dtype)
    prim = tuple(_scalar(_u.lin(r, q), like) for r in rows)
    if qd is None:
        inner = g
    else:
        rates = tuple(_scalar(_u.lin(r, qd), like) for r in rows)
        inner = lambda *x, g=g, rates=rates: jax.jvp(g, x, rates)  # noqa: E731  (g, ġ)
    parts = []  # per argument of g: (∂g, d/dt ∂g)
    for k in range(len(prim)):
        val, d = jax.jvp(inner, prim, tuple(one if m == k else zero for m in range(len(prim))))
        parts.append(d if qd is not None else (d, (_u.ZERO, _u.ZERO)))
    J = [[_u.add(*(_u.mul(float(r[j]), dg[c]) for r, (dg, _) in zip(rows, parts))) for j in range(n)]
         for c in range(2)]
    Jd = [[_u.add(*(_u.mul(float(r[j]), ddg[c]) for r, (_, ddg) in zip(rows, parts))) for j in range(n)]
          for c in range(2)]
    return list(val[0] if qd is not None else val), J, Jd


def _arc_inertia(L, Bth_i, q, qd, like, Bphi_i):
    """``(Q, dQ, w)`` of one arc-mass link (see :class:`ChainKinematics`)."""
    th = _scalar(_u.lin(Bth_i, q), like)
    L2 = L * L
    if qd is None:  # M needs Q only
        return [L2 * x for x in _arc.inertia_factors(th)], [_u.ZERO] * 3, [_u.ZERO, _u.ZERO]
    Q, dQ = jax.jvp(_arc.inertia_factors, (th,), (jnp.ones((), like.dtype),))
    w = [_u.lin(Bphi_i, qd), _u.lin(Bth_i, qd)]
    return [L2 * x for x in Q], [L2 * x for x in dQ], w


def _scalar(x, like):
    return jnp.zeros((), like.dtype) if _u.is_zero(x) else x


def _as_list(x):
    return _u.unstack(x) if hasattr(x, "shape") else list(x)


def chain_kinematics(robot: Robot, q, qd=None) -> ChainKinematics:
    """:class:`ChainKinematics` at ``q`` (and the time derivatives along ``qd`` when given);
    ``q``, ``qd`` are ``(n,)`` arrays or lists of scalars."""
    s = robot.structure
    Bphi, Bth, soft = s.chain_matrices
    q = _as_list(q)
    qd = None if qd is None else _as_list(qd)
    like = q[0]
    seg, J, Jd = [], [], []
    columns = [(_segment_fn(robot.lengths[i], bool(soft[i])), (Bphi[i], Bth[i]) if soft[i] else (Bphi[i],))
               for i in range(s.n_links)]  # ∂(φ, θ)/∂q
    columns += [(_bulge_fn(robot.lengths[i]), (Bphi[i], Bth[i])) for i in s.arc_links]
    for g, rows in columns:
        val, Ji, Jdi = _column(g, rows, q, qd, like)
        seg.append(val)
        J.append(Ji)
        Jd.append(Jdi)
    arc = tuple(_arc_inertia(robot.lengths[i], Bth[i], q, qd, like, Bphi[i]) for i in s.arc_links)
    return ChainKinematics(seg, J, Jd, arc)


def point_position(ck: ChainKinematics, weights) -> list:
    """``[2]``: x = Σ_i w_i seg_i for static column weights (a ``body_weights`` row; ones over the
    links: the tip; the columns after ``len(weights)`` are not used)."""
    return [_u.lin(weights, [sg[c] for sg in ck.seg[:len(weights)]]) for c in range(2)]


def point_jacobian(ck: ChainKinematics, weights, which: str = "J") -> list:
    """``[2][n]``: ∂x/∂q of x = Σ_i w_i seg_i (``which="Jdot"``: its time derivative along q̇)."""
    per_link = (ck.J if which == "J" else ck.Jdot)[:len(weights)]
    n = len(per_link[0][0])
    return [[_u.lin(weights, [pl[c][j] for pl in per_link]) for j in range(n)] for c in range(2)]


def link_accelerations(ck: ChainKinematics, v=None, a=None) -> list:
    """Per column ``[2]``: ∂seg_i/∂q · a + (d/dt ∂seg_i/∂q) · v, i.e. ∂seg_i[a] + ∂²seg_i[q̇, v]
    (``v = q̇, a = q̈``: the links' accelerations, then the arc centroid offsets')."""
    out = []
    for Ji, Jdi in zip(ck.J, ck.Jdot):
        out.append([_u.add(_u.ZERO if a is None else _u.dot(Ji[c], a), _u.ZERO if v is None else _u.dot(Jdi[c], v))
                    for c in range(2)])
    return out


class BodyKinematics(NamedTuple):
    """Per-body kinematic quantities at (q, q̇).

    ``J`` is ∂x_b/∂q for every point mass; ``Jdot`` its time derivative along q̇ (so
    ``Jdot @ v`` is the second derivative ∂²x_b[q̇, v]); ``Jr`` is the (constant) row
    ∂φ_b/∂q of every rotational body.
    """

    x: Float[Array, "nb 2"]
    J: Float[Array, "nb 2 n"]
    Jdot: Float[Array, "nb 2 n"]
    Jr: Float[Array, "nr n"]


def body_kinematics(robot: Robot, q: Float[Array, " n"], qd: Float[Array, " n"]) -> BodyKinematics:
    """Positions, Jacobians and their time derivatives of every body, as arrays (from
    :func:`chain_kinematics`)."""
    s = robot.structure
    ck = chain_kinematics(robot, q, qd)
    W = s.body_weights
    like = q[0]
    x = _u.stack([point_position(ck, w) for w in W], like)
    J = _u.stack([point_jacobian(ck, w) for w in W], like)
    Jd = _u.stack([point_jacobian(ck, w, "Jdot") for w in W], like)
    Jr = jnp.asarray(s.chain_matrices[0][[i for i, _ in s.rotation_bodies]], q.dtype).reshape(-1, s.n_vars)
    return BodyKinematics(x.reshape(-1, 2), J.reshape(-1, 2, s.n_vars), Jd.reshape(-1, 2, s.n_vars), Jr)


def robot_shape(robot: Robot, q: Float[Array, " n"], n_per_link: int = 16) -> Float[Array, "n_links k 2"]:
    """``(n_links, n_per_link, 2)``: points along every link (σ from 0 to 1) for drawing the robot."""
    sig = jnp.linspace(0.0, 1.0, n_per_link, dtype=q.dtype)
    links = tuple(i for i in range(robot.structure.n_links) for _ in range(n_per_link))
    pts = link_points(robot, q, links, jnp.tile(sig, robot.structure.n_links))
    return pts.reshape(robot.structure.n_links, n_per_link, 2)
