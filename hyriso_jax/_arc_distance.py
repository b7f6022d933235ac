"""The distance from points to a circular arc in the arc's own plane, in closed form (shared by
the planar and the spatial whole-body clearance)."""

import jax.numpy as jnp


def arc_distance_squared(a, b, th, L):
    """``(d², on_arc)``: the squared in-plane distance from the point (a, b) to the circle of an arc,
    and whether the circle's nearest point lies on the arc; broadcasts.

    The arc starts at the origin with tangent (1, 0) and bends toward +b by ``th`` ≥ 0 over
    length ``L``: curvature κ = θ/L, s ↦ (sin κs, 1 − cos κs)/κ, s ∈ [0, L], on the circle of
    centre (0, 1/κ) and radius 1/κ.  A point at (a, b) is nearest to the circle at the circle's
    point in direction (κa, 1 − κb) from the centre's antipode, i.e. at the angle ψ* of
    (x, y) = (1 − κb, κa), at the distance ``|w − 1|/κ = |κa² − 2b + κb²| / (w + 1)``,
    w = ‖(x, y)‖.  That point lies on the arc iff ψ* ∈ [0, θ] (mod 2π): for θ ≤ π iff a ≥ 0 and
    ``C = a cos θ − L·(sin θ/θ)·x ≤ 0`` (C is (y cos θ − x sin θ)/κ, the side of the end
    direction), for π < θ < 2π iff a ≥ 0 or C ≤ 0, always for θ ≥ 2π.  Where ``on_arc`` is
    False the nearest point of the arc is one of its ends (the distance to the circle grows with
    the angle from ψ*).  Regular at θ = 0: no expression divides by κ, and the test becomes
    0 ≤ a ≤ L (the segment's projection) with the distance |b|.
    """
    k = th / L
    x = 1.0 - k * b
    w = jnp.sqrt(x * x + (k * a) ** 2)
    d2 = ((k * a * a - 2.0 * b + k * b * b) / (w + 1.0)) ** 2
    tiny = th < 1e-4
    sinc = jnp.where(tiny, 1.0 - th * th / 6.0, jnp.sin(th) / jnp.where(tiny, 1.0, th))  # error < θ⁴/120
    C = a * jnp.cos(th) - L * sinc * x
    on_arc = jnp.where(th <= jnp.pi, (a >= 0) & (C <= 0), (th >= 2 * jnp.pi) | (a >= 0) | (C <= 0))
    return d2, on_arc
