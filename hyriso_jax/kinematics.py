"""Planar forward kinematics: points on links, orientations, the tip h(q), Jacobians.

Convention: an absolute orientation φ points along ``[sin φ, cos φ]`` (zero = +y, positive turns
toward +x).  A soft link of length L bending by θ has chord length ``L·S(θ)`` with
``S(θ) = sin(θ/2)/(θ/2)`` along ``φ + θ/2``; its point at arc fraction σ is the tip formula with
``L → σL``, ``θ → σθ``.  Everything is smooth at θ = 0 (``S`` switches to its Taylor series
there), so first and second derivatives stay finite and continuous.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .robot import Robot

_SERIES_BELOW = 0.1  # |x| below which S(x) uses its Taylor series (truncation error < 1e-20)


def chord_factor(x: Float[Array, "..."]) -> Float[Array, "..."]:
    """``S(x) = sin(x/2)/(x/2)``, smooth with exact derivatives of every order at ``x = 0``."""
    x2 = x * x
    small = jnp.abs(x) < _SERIES_BELOW
    # 1 - x²/24 + x⁴/1920 - x⁶/322560 + x⁸/92897280  (sin(y)/y with y = x/2)
    series = 1.0 + x2 * (-1.0 / 24 + x2 * (1.0 / 1920 + x2 * (-1.0 / 322560 + x2 * (1.0 / 92897280))))
    safe = jnp.where(small, 1.0, x)  # double-where: no 0/0 in the unused branch's derivative
    direct = jnp.sin(safe / 2) / (safe / 2)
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
    """Several points at once: ``links`` static, ``sigmas`` an array (leaf) of arc fractions."""
    f = link_frames(robot, q)
    idx = np.asarray(links, dtype=int)
    soft = jnp.asarray(robot.structure.chain_matrices[2][idx], q.dtype)
    st = sigmas * f.bend[idx]
    ell = sigmas * robot.lengths[idx] * jnp.where(soft > 0, chord_factor(st), 1.0)
    return f.base[idx] + ell[:, None] * _direction(f.phi[idx] + 0.5 * soft * st)


def tip_position(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " 2"]:
    """The task-space tip position X = h(q)."""
    return link_frames(robot, q).tip


def tip_jacobian(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "2 n"]:
    """J(q) = ∂h/∂q (forward-mode autodiff)."""
    return jax.jacfwd(tip_position, argnums=1)(robot, q)


def body_points(robot: Robot, q: Float[Array, " n"]) -> Float[Array, "nb 2"]:
    """Positions of the point masses, in the order of ``structure.point_bodies``.

    Rigid links: centroid; soft links: centre of the chord (augmented formulation);
    motors: the base point of their link; end effector: the tip.  All are fixed combinations
    of the links' chord vectors (``structure.body_weights``).
    """
    W = jnp.asarray(robot.structure.body_weights, q.dtype)
    return jnp.sum(W[:, :, None] * link_frames(robot, q).segments[None], axis=1)


def body_angles(robot: Robot, q: Float[Array, " n"]) -> Float[Array, " nr"]:
    """Absolute orientations of the rigid links that carry a rotational inertia."""
    s = robot.structure
    if not s.rotation_bodies:
        return jnp.zeros((0,), q.dtype)
    Bphi = s.chain_matrices[0][[i for i, _ in s.rotation_bodies]]
    return _matvec(Bphi, q)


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
    """Positions, Jacobians and their time derivatives of every body, by forward-mode autodiff."""
    pts = lambda q_: body_points(robot, q_)  # noqa: E731
    jac = jax.jacfwd(pts)
    J, Jdot = jax.jvp(jac, (q,), (qd,))  # one nested jvp: ∂J/∂q · q̇
    Jr = jax.jacfwd(lambda q_: body_angles(robot, q_))(q)
    return BodyKinematics(pts(q), J, Jdot, Jr)


def robot_shape(robot: Robot, q: Float[Array, " n"], n_per_link: int = 16) -> Float[Array, "n_links k 2"]:
    """Points along every link (σ from 0 to 1) for drawing the robot."""
    sig = jnp.linspace(0.0, 1.0, n_per_link, dtype=q.dtype)
    links = tuple(i for i in range(robot.structure.n_links) for _ in range(n_per_link))
    pts = link_points(robot, q, links, jnp.tile(sig, robot.structure.n_links))
    return pts.reshape(robot.structure.n_links, n_per_link, 2)
