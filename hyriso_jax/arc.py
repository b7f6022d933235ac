"""Inertia of a uniform constant-curvature arc (a soft link with ``mass_model = "arc"``).

A soft link of length L, base p, base orientation φ and bending θ carries its mass m with
uniform line density along the arc.  Its point at arc fraction σ is ``x(σ) = p + r(σ)``; its
centroid ``c = ∫₀¹ x(σ) dσ`` and the velocities relative to the centroid are exact integrals
over σ, in closed form as functions of θ times powers of L:

* **Centroid** (from the base): ``L [½ S(θ) d(φ + θ/2) + H(θ) n(φ + θ/2)]`` with the chord factor
  ``S(θ) = sin(θ/2)/(θ/2)``, ``d(ψ) = [sin ψ, cos ψ]``, ``n(ψ) = ∂d/∂ψ = [cos ψ, −sin ψ]`` and

      H(θ) = (θ cos(θ/2) − 2 sin(θ/2)) / θ²  = −θ/12 + θ³/480 − …   (:func:`centroid_offset_factor`);

  the centroid lies on the chord's perpendicular bisector, |H| L away from the chord centre.
* **Kinetic energy** (exact, for the deforming arc: König's theorem)

      T = ½ m |ċ|² + ½ m L² [Q_φφ(θ) φ̇² + 2 Q_φθ(θ) φ̇ θ̇ + Q_θθ(θ) θ̇²],

      Q_φφ(θ) = (θ² − 2 + 2 cos θ) / θ⁴                        = 1/12 − θ²/360 + …,
      Q_φθ(θ) = Q_φφ(θ) / 2,
      Q_θθ(θ) = (θ⁴ + 12 θ sin θ + 24 cos θ − 24) / (3 θ⁶)   = 1/45 − θ²/1680 + …

  (:func:`inertia_factors`): ``m L² Q_φφ`` is the arc's moment of inertia about its centroid,
  ``Q_φθ`` and ``Q_θθ`` the kinetic energy of its change of shape.  The 2×2 matrix Q(θ) is
  positive definite for every θ (at θ = 0: det = 1/4320), so a soft link with arc mass moves
  mass under every motion of its two coordinates.

Every function switches to its Taylor series (entire functions, all coefficients in closed form)
for ``|θ| < _SERIES_BELOW``, so that values and derivatives of every order are exact at θ = 0
and the closed forms are used only where their cancellation costs at most a few ulps.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, Float

from . import _unrolled as _u

# |θ| below which the Taylor series are used; there, with the terms below, the truncation is below
# 1e-16 of each function's value (and of its first two derivatives); above it the closed forms
# lose at most ~1e-14 to cancellation (tests/test_arc_mass.py checks both against mpmath)
_SERIES_BELOW = 3.0

# coefficients of x = θ² (k = 0, 1, …), as many as that needs
_H_COEF = tuple((-1) ** (k + 1) * (k + 1) / (2 ** (2 * k + 1) * math.factorial(2 * k + 3)) for k in range(11))
_QPP_COEF = tuple(2 * (-1) ** k / math.factorial(2 * k + 4) for k in range(13))
_QTT_COEF = tuple(8 * (-1) ** k * (k + 2) / math.factorial(2 * k + 6) for k in range(13))


def _horner(coef, x):
    out = coef[-1]
    for c in coef[-2::-1]:
        out = c + x * out
    return out


def _branches(theta):
    """``(small, safe)``: the series mask and θ with the series region replaced by a value where
    the closed forms are harmless (double-where: no 0/0 in the unused branch's derivatives)."""
    small = jnp.abs(theta) < _SERIES_BELOW
    return small, jnp.where(small, _SERIES_BELOW, theta)


def centroid_offset_factor(theta: Float[Array, "..."]) -> Float[Array, "..."]:
    """``H(θ) = (θ cos(θ/2) − 2 sin(θ/2))/θ²``: the arc's centroid lies ``H(θ) L`` from the chord
    centre along ``n(φ + θ/2)`` (odd in θ, H(0) = 0, H'(0) = −1/12)."""
    small, t = _branches(theta)
    sn, cs = _u.sincos(0.5 * t)
    direct = (t * cs - 2.0 * sn) / (t * t)
    return jnp.where(small, theta * _horner(_H_COEF, theta * theta), direct)


def inertia_factors(theta: Float[Array, "..."]) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """``(Q_φφ, Q_φθ, Q_θθ)(θ)``: the arc's kinetic energy relative to its centroid is
    ``½ m L² [Q_φφ φ̇² + 2 Q_φθ φ̇θ̇ + Q_θθ θ̇²]`` (even in θ; 1/12, 1/24, 1/45 at θ = 0)."""
    small, t = _branches(theta)
    sn, cs = _u.sincos(t)
    t2 = t * t
    pp = (t2 - 2.0 + 2.0 * cs) / (t2 * t2)
    tt = (t2 * t2 + 12.0 * t * sn + 24.0 * cs - 24.0) / (3.0 * t2 * t2 * t2)
    x = theta * theta
    pp = jnp.where(small, _horner(_QPP_COEF, x), pp)
    tt = jnp.where(small, _horner(_QTT_COEF, x), tt)
    return pp, 0.5 * pp, tt
