"""Task-space references X_d(t); Ẋ_d comes from JAX (:func:`reference_velocity`), never by hand.

Every reference is an :class:`AbstractReference`: numeric leaves, ``__call__(t) -> (d,)`` and
``breakpoints()``, the times where X_d is not smooth (the step-size controller steps onto them).
Write your own by subclassing :class:`AbstractReference`; the built-in ones are final.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._unrolled import sincos
from .robot import check_finite


class AbstractReference(eqx.Module):
    """A task-space reference X_d(t) (``d``: 2 for a planar robot, 3 for a spatial one),
    differentiable in t (Ẋ_d by ``jax.jvp``)."""

    @abc.abstractmethod
    def __call__(self, t: Float[Array, ""]) -> Float[Array, " d"]:
        """X_d(t)."""

    def breakpoints(self) -> Float[Array, " k"]:
        """Times at which X_d has a kink (none for smooth references)."""
        return jnp.zeros((0,))


class Circle(AbstractReference):
    """``X_d = center + [rx sin(ω t + φ₀), ry cos(ω t + φ₀)]`` (the paper's oblique circle:
    center (−0.75, 2.5), rx = 1.75, ry = 1, ω = π/4)."""

    center: Float[Array, " 2"]
    radii: Float[Array, " 2"]
    omega: Float[Array, ""]
    phase: Float[Array, ""]

    def __init__(self, center=(-0.75, 2.5), radii=(1.75, 1.0), omega=0.25 * np.pi, phase=0.0):
        for name, v in (("center", center), ("radii", radii), ("omega", omega), ("phase", phase)):
            check_finite(f"circle.{name}", v)
        self.center = jnp.asarray(center, dtype=float)
        self.radii = jnp.asarray(radii, dtype=float)
        self.omega = jnp.asarray(omega, dtype=float)
        self.phase = jnp.asarray(phase, dtype=float)

    def __call__(self, t):
        w = self.omega * t + self.phase
        return self.center + self.radii * jnp.stack(sincos(w))


class Helix(AbstractReference):
    """A spatial reference: ``X_d = center + [r sin(ω t + φ₀), r cos(ω t + φ₀), rise · t]``, a
    helix about the vertical through ``center`` (``3``), climbing ``rise`` metres per second."""

    center: Float[Array, " 3"]
    radius: Float[Array, ""]
    omega: Float[Array, ""]
    rise: Float[Array, ""]
    phase: Float[Array, ""]

    def __init__(self, center, radius, omega, rise=0.0, phase=0.0):
        center = np.asarray(center, dtype=float)
        if center.shape != (3,):
            raise ValueError(f"helix.center: expected 3 numbers [x, y, z], got shape {center.shape}")
        for name, v in (("center", center), ("radius", radius), ("omega", omega), ("rise", rise), ("phase", phase)):
            check_finite(f"helix.{name}", v)
        self.center = jnp.asarray(center)
        self.radius = jnp.asarray(radius, dtype=float)
        self.omega = jnp.asarray(omega, dtype=float)
        self.rise = jnp.asarray(rise, dtype=float)
        self.phase = jnp.asarray(phase, dtype=float)

    def __call__(self, t):
        sn, cs = sincos(self.omega * t + self.phase)
        return self.center + jnp.stack([self.radius * sn, self.radius * cs, self.rise * t])


class Waypoints(AbstractReference):
    """Piecewise-linear path through ``points`` at ``times`` (held constant before the first and
    after the last time): the paper's Table I is ``paper_lines()``."""

    times: Float[Array, " k"]
    points: Float[Array, "k 2"]

    def __init__(self, times, points):
        times = np.asarray(times, dtype=float)
        points = np.asarray(points, dtype=float)
        if times.ndim != 1 or points.shape != (times.shape[0], 2):
            raise ValueError(f"waypoints: times must be (k,) and points (k, 2); got {times.shape} and {points.shape}")
        check_finite("waypoints.times", times)
        check_finite("waypoints.points", points)
        if np.any(np.diff(times) <= 0):
            raise ValueError(f"waypoints.times: must be strictly increasing, got {times.tolist()}")
        self.times = jnp.asarray(times)
        self.points = jnp.asarray(points)

    def __call__(self, t):
        return jnp.stack([jnp.interp(t, self.times, self.points[:, i]) for i in range(2)])

    def breakpoints(self):
        return self.times


class SetPoint(AbstractReference):
    """A constant target (``d`` numbers: a planar or a spatial point)."""

    point: Float[Array, " d"]

    def __init__(self, point):
        check_finite("setpoint.point", point)
        self.point = jnp.asarray(point, dtype=float)

    def __call__(self, t):
        return self.point + 0.0 * t


def paper_circle() -> Circle:
    """Sec. V-B-1: x = −0.75 + 1.75 sin(0.25πt), y = 2.5 + cos(0.25πt)."""
    return Circle()


def paper_lines() -> Waypoints:
    """Table I: the line segments of the cluttered scenario."""
    times = [0.0, 2.0, 5.75, 17.0, 27.0, 32.0, 37.0, 39.5]
    points = [[-0.75, 3.25], [-0.75, 3.25], [0.0, 3.25], [0.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0], [1.0, 1.5]]
    return Waypoints(times, points)


def reference_velocity(ref: AbstractReference, t: Float[Array, ""]) -> tuple[Float[Array, " d"], Float[Array, " d"]]:
    """``(X_d(t), Ẋ_d(t))`` by one forward-mode derivative."""
    return jax.jvp(ref, (t,), (jnp.ones_like(t),))
