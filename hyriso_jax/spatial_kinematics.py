"""Spatial forward kinematics: frames, points on links, the tip h(q) ∈ R³, Jacobians.

Conventions (:mod:`hyriso_jax.spatial_robot`): +z up, every link along its frame's third axis;
a revolute joint turns by q about its static unit axis u, ``R_u(q) = I + sin q [u]× + (1 − cos q) [u]×²``.

A soft segment of length L bending by ``(θx, θy)`` (θ² = θx² + θy²) turns its frame by the
rotation vector ``w = (−θy, θx, 0)`` and reaches the local tip ``L (f₂ θx, f₂ θy, f₁)`` with

    f₁(θ²) = sin θ / θ,        f₂(θ²) = (1 − cos θ) / θ²,
    R_bend = I + f₁ [w]× + f₂ [w]×²          (Rodrigues' formula).

Both are entire functions of θ², evaluated as ``S(θ) cos(θ/2)`` and ``S(θ)²/2`` with the planar
chord factor ``S(θ) = sin(θ/2)/(θ/2)`` (no cancellation) and by their Taylor series in θ² near
zero: every quantity is a smooth function of (θx, θy), with exact derivatives of every order at
zero bending, where no direction of bending is singled out.  The point at arc fraction σ is the
tip formula with L → σL and (θx, θy) → σ(θx, θy); the chord centre is the base plus half the
chord.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._arc_distance import arc_distance_squared
from .spatial_robot import SpatialRobot

# θ² below which f₁, f₂ use their Taylor series: 0.01 in float64 (θ < 0.1; the truncation after the
# θ¹⁰ term is below 1e-21), 1.0 in float32 (θ < 1; truncation after θ¹² below 1e-12)
_SERIES_BELOW = 0.01
_SERIES_BELOW_SINGLE = 1.0
_F1 = tuple((-1) ** k / float(np.prod(np.arange(1, 2 * k + 2))) for k in range(7))  # 1/(2k+1)!
_F2 = tuple((-1) ** k / float(np.prod(np.arange(1, 2 * k + 3))) for k in range(7))  # 1/(2k+2)!

_EZ = np.array([0.0, 0.0, 1.0])


def _horner(coef, x):
    out = coef[-1]
    for c in coef[-2::-1]:
        out = c + x * out
    return out


def bend_functions(t: Float[Array, "..."]) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """``(f₁, f₂)(t)`` with t = θ²: ``sin θ/θ`` and ``(1 − cos θ)/θ²``, smooth at t = 0."""
    double = jnp.finfo(jnp.result_type(t)).bits >= 64
    small = t < (_SERIES_BELOW if double else _SERIES_BELOW_SINGLE)
    safe = jnp.sqrt(jnp.where(small, 1.0, t))  # double-where: no 1/√0 in the unused branch
    half = 0.5 * safe
    sn, cs = jnp.sin(half), jnp.cos(half)
    S = sn / half
    return jnp.where(small, _horner(_F1, t), S * cs), jnp.where(small, _horner(_F2, t), 0.5 * S * S)


def skew(w: Float[Array, " 3"]) -> Float[Array, "3 3"]:
    """``[w]×``, the matrix of w × (·)."""
    z = jnp.zeros_like(w[0])
    return jnp.stack([jnp.stack([z, -w[2], w[1]]), jnp.stack([w[2], z, -w[0]]), jnp.stack([-w[1], w[0], z])])


def joint_rotation(axis, angle: Float[Array, ""]) -> Float[Array, "3 3"]:
    """``(3, 3)``: the rotation by ``angle`` about the static unit ``axis`` (3 numbers)."""
    u = np.asarray(axis, dtype=float)
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    dt = jnp.result_type(angle)
    return jnp.eye(3, dtype=dt) + jnp.sin(angle) * jnp.asarray(K, dt) + (1.0 - jnp.cos(angle)) * jnp.asarray(K @ K, dt)


def bend(bx: Float[Array, ""], by: Float[Array, ""]) -> tuple[Float[Array, "3 3"], Float[Array, " 3"]]:
    """``(R_bend, c)``: the tip frame of a unit-length soft segment bending by (θx, θy) relative
    to its base frame, and its local tip ``c = (f₂ θx, f₂ θy, f₁)`` (times L for length L)."""
    f1, f2 = bend_functions(bx * bx + by * by)
    z = jnp.zeros_like(bx)
    W = jnp.stack([jnp.stack([z, z, bx]), jnp.stack([z, z, by]), jnp.stack([-bx, -by, z])])  # [w]×, w = (−θy, θx, 0)
    W2 = jnp.stack([jnp.stack([-bx * bx, -bx * by, z]), jnp.stack([-bx * by, -by * by, z]),
                    jnp.stack([z, z, -(bx * bx + by * by)])])  # [w]×² = w wᵀ − θ² I
    R = jnp.eye(3, dtype=W.dtype) + f1 * W + f2 * W2
    return R, jnp.stack([f2 * bx, f2 * by, f1])


class SpatialFrames(NamedTuple):
    """Base point and base frame (after the joint) of every link, the tip and its frame, and the
    chord vector of every link (tip − base)."""

    base: Float[Array, "n_links 3"]
    R: Float[Array, "n_links 3 3"]
    tip: Float[Array, " 3"]
    R_tip: Float[Array, "3 3"]
    segments: Float[Array, "n_links 3"]


def _bending(robot: SpatialRobot, q, link: int):
    ix, iy = robot.structure.bend_var[link]
    return q[ix], q[iy]


def link_frames(robot: SpatialRobot, q: Float[Array, " n"]) -> SpatialFrames:
    """The whole chain: per link its joint rotation, then its rigid translation ``L e_z`` or its
    soft segment's bending (:func:`bend`)."""
    s = robot.structure
    R = jnp.eye(3, dtype=q.dtype)
    p = jnp.zeros(3, q.dtype)
    bases, frames, segs = [], [], []
    for i in range(s.n_links):
        if s.joint_var[i] >= 0:
            R = R @ joint_rotation(s.axes[i], q[s.joint_var[i]])
        bases.append(p)
        frames.append(R)
        L = robot.lengths[i]
        if s.kinds[i] == "rigid":
            seg = L * R[:, 2]
        else:
            Rb, c = bend(*_bending(robot, q, i))
            seg = L * (R @ c)
            R = R @ Rb
        segs.append(seg)
        p = p + seg
    return SpatialFrames(jnp.stack(bases), jnp.stack(frames), p, R, jnp.stack(segs))


def link_points(robot: SpatialRobot, q: Float[Array, " n"], links: tuple[int, ...],
                sigmas: Float[Array, " k"]) -> Float[Array, "k 3"]:
    """``(k, 3)``: the points at arc fractions ``sigmas`` (an array) of the static ``links``."""
    f = link_frames(robot, q)
    out = []
    for j, i in enumerate(links):
        sig = sigmas[j]
        L = robot.lengths[i]
        if robot.structure.kinds[i] == "rigid":
            local = jnp.asarray(_EZ, q.dtype) * (sig * L)
        else:
            bx, by = _bending(robot, q, i)
            local = sig * L * bend(sig * bx, sig * by)[1]
        out.append(f.base[i] + f.R[i] @ local)
    return jnp.stack(out)


def link_distances(robot: SpatialRobot, q: Float[Array, " n"], points: Float[Array, "m 3"]) -> Float[Array, "n_links m"]:
    """``(n_links, m)``: the distance from each point to each whole link, in closed form.

    A link is its centreline: a rigid link the segment from its base to its tip, a soft link the
    constant-curvature arc of its points at arc fractions σ ∈ [0, 1] (a segment at zero bending).
    In a link's base frame (after its joint) a point is at (x, y, a), a along the link's tangent
    e_z.  A rigid link's distance is that to the projection onto its segment.  A soft segment
    bending by (θx, θy) lies in the plane of e_z and u = (θx, θy)/θ, θ = ‖(θx, θy)‖: with
    b = (x, y)·u and the offset from that plane h² = x² + y² − b², every arc point A has
    |P − A|² = h² + (in-plane distance)², so the distance is that of the planar arc
    (``hyriso_jax._arc_distance.arc_distance_squared``) with h² added where the circle's nearest
    point lies on the arc, else the smaller distance to the base and the tip.  Exact to rounding
    for any bending, and regular at θ = 0 (b = 0, h² = x² + y²).  Not meant for differentiation
    (the metrics use it).
    """
    s = robot.structure
    f = link_frames(robot, q)
    rel = points[None, :, :] - f.base[:, None, :]  # (n_links, m, 3)
    local = jnp.einsum("lij,lmi->lmj", f.R, rel)  # Rᵀ rel
    x, y, a = local[..., 0], local[..., 1], local[..., 2]
    rho2 = x * x + y * y
    out = []
    for i in range(s.n_links):
        L = robot.lengths[i]
        if s.kinds[i] == "rigid":
            out.append((a[i] - jnp.clip(a[i], 0.0, L)) ** 2 + rho2[i])
            continue
        bx, by = _bending(robot, q, i)
        th2 = bx * bx + by * by
        th = jnp.sqrt(jnp.where(th2 > 0, th2, 1.0))
        b = jnp.where(th2 > 0, (x[i] * bx + y[i] * by) / th, 0.0)
        th = jnp.where(th2 > 0, th, 0.0)
        h2 = jnp.maximum(rho2[i] - b * b, 0.0)
        d_circle, on_arc = arc_distance_squared(a[i], b, th, L)
        tip = f.base[i] + f.segments[i]
        d_ends = jnp.minimum(jnp.sum(rel[i] ** 2, axis=-1), jnp.sum((points - tip) ** 2, axis=-1))
        out.append(jnp.where(on_arc, h2 + d_circle, d_ends))
    return jnp.sqrt(jnp.stack(out))


def link_point(robot: SpatialRobot, q: Float[Array, " n"], link: int, sigma) -> Float[Array, " 3"]:
    """``(3,)``: the point at arc fraction ``sigma`` ∈ [0, 1] of ``link`` (static index)."""
    return link_points(robot, q, (link,), jnp.reshape(jnp.asarray(sigma, q.dtype), (1,)))[0]


def tip_position(robot: SpatialRobot, q: Float[Array, " n"]) -> Float[Array, " 3"]:
    """``(3,)``: the task-space tip position X = h(q)."""
    return link_frames(robot, q).tip


def tip_jacobian(robot: SpatialRobot, q: Float[Array, " n"]) -> Float[Array, "3 n"]:
    """``(3, n)``: J(q) = ∂h/∂q (forward-mode autodiff)."""
    return jax.jacfwd(lambda q_: tip_position(robot, q_))(q)


def body_points(robot: SpatialRobot, q: Float[Array, " n"]) -> Float[Array, "nb 3"]:
    """``(nb, 3)``: the point masses in the order of ``structure.point_bodies``: motors at their
    link's base, rigid centroids, soft chord centres, the end effector at the tip."""
    s = robot.structure
    f = link_frames(robot, q)
    pts = []
    for kind, i, _ in s.point_bodies:
        if kind == "motor":
            pts.append(f.base[i])
        elif kind == "link":
            pts.append(f.base[i] + 0.5 * f.segments[i])  # rigid centroid, or soft chord centre
        else:
            pts.append(f.tip)
    return jnp.stack(pts)


def body_rotations(robot: SpatialRobot, q: Float[Array, " n"]) -> Float[Array, "nr 3 3"]:
    """``(nr, 3, 3)``: the frames of the rigid links with a rotational inertia
    (``structure.rotation_bodies``)."""
    s = robot.structure
    if not s.rotation_bodies:
        return jnp.zeros((0, 3, 3), q.dtype)
    f = link_frames(robot, q)
    return f.R[np.array([i for i, _, _ in s.rotation_bodies], dtype=int)]


def robot_shape(robot: SpatialRobot, q: Float[Array, " n"], n_per_link: int = 16) -> Float[Array, "n_links k 3"]:
    """``(n_links, n_per_link, 3)``: points along every link (σ from 0 to 1) for drawing."""
    n = robot.structure.n_links
    sig = jnp.tile(jnp.linspace(0.0, 1.0, n_per_link, dtype=q.dtype), n)
    links = tuple(i for i in range(n) for _ in range(n_per_link))
    return link_points(robot, q, links, sig).reshape(n, n_per_link, 3)
