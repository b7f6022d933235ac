"""Null-space subtasks (Sec. IV): potentials f(q) and ψ = −∇f (eq. 13) by ``jax.grad``.

The paper's obstacle potential ``(min{0, (d²−R²)/(d²−r²)})²`` has a pole at d = r and, taken
literally, vanishes again for d < r (both signs flip), so a point that got inside r would feel no
push at all.  Here the denominator u = d² − r² is replaced by the smooth positive maximum
``ũ = (u + √(u² + 4δ²))/2``, which equals u to within δ²/u away from the pole, equals δ at the
pole and tends to δ²/|u| inside it: the potential is finite (a polynomial in d) everywhere, keeps
growing toward the obstacle inside r, and ψ points out of the obstacle.  δ = ``softening·(R² − r²)``
(default softening 1e-4: the relative change of f is about 2(δ/u)², below 1e-4 once u > 0.015 (R² − r²)).
The joint-limit potential is treated the same way at its poles q = q_min, q_max.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .plant import loop_model
from .robot import AbstractRobot, check_finite


def _weight(field: str, w) -> float:
    w = float(w)
    if not (np.isfinite(w) and w >= 0):
        raise ValueError(f"{field}: expected a finite number >= 0, got {w}")
    return w


def _softening(field: str, s) -> float:
    s = float(s)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"{field}: expected a finite number > 0, got {s}")
    return s


def _soft_positive(u, delta):
    """Smooth positive maximum of u and 0: ≈ u for u ≫ δ, δ at u = 0, δ²/|u| for u ≪ −δ."""
    return 0.5 * (u + jnp.sqrt(u * u + 4.0 * delta * delta))


class AbstractSubtask(eqx.Module):
    """A potential f(robot, q) whose negative gradient is the null-space velocity ψ (eq. 13).

    Write your own by subclassing it and implementing :meth:`potential` (traceable, twice
    differentiable in q: the closed loop differentiates ψ along q̇); the built-in ones are final.
    """

    @abc.abstractmethod
    def potential(self, robot: AbstractRobot, q: Float[Array, " n"]) -> Float[Array, ""]:
        """f(q), a scalar."""

    def switched_off(self) -> AbstractSubtask | None:
        """A copy of the same structure (pytree and static fields) whose potential is zero (ψ = 0),
        so that a scenario without this subtask can run on the compiled program of one with it;
        None if there is no such copy (the default)."""
        return None


class ObstacleAvoidance(AbstractSubtask):
    """Σ_k Σ_j (min{0, (d²_jk − R²)/(d²_jk − r²)})² over robot points j and obstacles k.

    Attributes:
        centers: ``(m, d)`` obstacle positions X_k (d = 2 planar: discs; d = 3 spatial: spheres).
        r: safe distance (pole), R: avoidance distance (> r); scalars or ``(m,)``.
        links: static link index of each robot point; sigmas: ``(p,)`` their arc fractions.
        weight: multiplies f.
    """

    centers: Float[Array, "m d"]
    r: Float[Array, " m"]
    R: Float[Array, " m"]
    sigmas: Float[Array, " p"]
    weight: Float[Array, ""]
    links: tuple[int, ...] = eqx.field(static=True)
    softening: float = eqx.field(static=True, default=1e-4)

    def __init__(self, centers, r, R, points, weight=1.0, softening=1e-4):
        centers = np.atleast_2d(np.asarray(centers, dtype=float))
        m = centers.shape[0]
        r = np.broadcast_to(np.asarray(r, dtype=float), (m,))
        R = np.broadcast_to(np.asarray(R, dtype=float), (m,))
        check_finite("obstacles.centers", centers)
        check_finite("obstacles.r", r)
        check_finite("obstacles.R", R)
        sig = np.asarray([float(s) for _, s in points])
        if not np.all((sig >= 0) & (sig <= 1)):  # (NaN fails too)
            raise ValueError(f"obstacles.points: arc fractions sigma must be in [0, 1], got {sig.tolist()}")
        weight = _weight("obstacles.weight", weight)
        softening = _softening("obstacles.softening", softening)
        if np.any(r <= 0) or np.any(R <= r):
            raise ValueError(f"obstacles: need 0 < r < R for every obstacle, got r={r.tolist()}, R={R.tolist()}")
        self.centers = jnp.asarray(centers)
        self.r = jnp.asarray(r)
        self.R = jnp.asarray(R)
        self.links = tuple(int(l) for l, _ in points)
        self.sigmas = jnp.asarray([float(s) for _, s in points])
        self.weight = jnp.asarray(float(weight))
        self.softening = float(softening)

    def points(self, robot: AbstractRobot, q):
        """``(p, d)``: the monitored robot points."""
        return loop_model(robot).link_points(robot, q, self.links, self.sigmas)

    def distances(self, robot: AbstractRobot, q) -> Float[Array, "p m"]:
        """Distance of every robot point to every obstacle."""
        d2 = jnp.sum((self.points(robot, q)[:, None, :] - self.centers[None]) ** 2, -1)
        return jnp.sqrt(d2)

    def potential(self, robot, q):
        d2 = jnp.sum((self.points(robot, q)[:, None, :] - self.centers[None]) ** 2, -1)
        delta = self.softening * (self.R**2 - self.r**2)
        ratio = (d2 - self.R**2) / _soft_positive(d2 - self.r**2, delta)
        return self.weight * jnp.sum(jnp.minimum(0.0, ratio) ** 2)

    def switched_off(self):
        """Weight 0: f = 0 and ψ = 0."""
        return eqx.tree_at(lambda s: s.weight, self, 0.0 * self.weight)


class JointLimits(AbstractSubtask):
    """Π_j 1/((q_max,j − q_j)(q_j − q_min,j)) over the limited variables (paper Sec. IV-B).

    Variables with an infinite limit on either side take no part (their factor is 1).
    """

    q_min: Float[Array, " n"]
    q_max: Float[Array, " n"]
    weight: Float[Array, ""]
    active: tuple[bool, ...] = eqx.field(static=True)
    softening: float = eqx.field(static=True, default=1e-4)

    def __init__(self, q_min, q_max, weight=1.0, softening=1e-4):
        q_min = np.asarray(q_min, dtype=float)
        q_max = np.asarray(q_max, dtype=float)
        if q_min.shape != q_max.shape or q_min.ndim != 1:
            raise ValueError(f"joint limits: q_min and q_max must be vectors of equal length, got {q_min.shape}, {q_max.shape}")
        # ±inf: that variable is not limited (on purpose); NaN is refused, and so are q_min = +inf, q_max = -inf
        check_finite("joint_limits.q_min", q_min, nan_only=True)
        check_finite("joint_limits.q_max", q_max, nan_only=True)
        if np.any(q_min == np.inf) or np.any(q_max == -np.inf):
            raise ValueError(f"joint_limits: q_min = +inf or q_max = -inf limits nothing; use q_min = -inf, q_max = inf "
                             f"for no limit, got q_min = {q_min.tolist()}, q_max = {q_max.tolist()}")
        weight = _weight("joint_limits.weight", weight)
        softening = _softening("joint_limits.softening", softening)
        active = np.isfinite(q_min) & np.isfinite(q_max)
        if np.any(q_max[active] <= q_min[active]):
            raise ValueError(f"joint limits: need q_min < q_max, got q_min={q_min.tolist()}, q_max={q_max.tolist()}")
        self.active = tuple(bool(a) for a in active)
        self.q_min = jnp.asarray(np.where(active, q_min, -1.0))
        self.q_max = jnp.asarray(np.where(active, q_max, 1.0))
        self.weight = jnp.asarray(float(weight))
        self.softening = float(softening)

    def potential(self, robot, q):
        delta = self.softening * (self.q_max - self.q_min) ** 2
        factor = 1.0 / (_soft_positive((self.q_max - q) * (q - self.q_min), delta))
        factor = jnp.where(jnp.asarray(self.active), factor, 1.0)
        return self.weight * jnp.prod(factor)

    def switched_off(self):
        """Weight 0: f = 0 and ψ = 0."""
        return eqx.tree_at(lambda s: s.weight, self, 0.0 * self.weight)


class JointCentring(AbstractSubtask):
    """½ w ‖q − q_c‖²: a joint-centring potential, ψ = −w (q − q_c) through eq. (13).

    Not in the paper: a simple null-space term that holds the internal (self-)motion which
    the task leaves free when ψ = 0 (the study's null-space ablation).  Its gradient lies partly
    in the task space, but (I − J⁺J) in v removes that part, so it does not change eq. (4).

    Attributes:
        center: ``(α,)`` the configuration q_c it pulls toward (e.g. the initial pose).
        weight: w ≥ 0 [1/s] (0: ψ = 0 exactly, the paper's loop).
    """

    center: Float[Array, " n"]
    weight: Float[Array, ""]

    def __init__(self, center, weight=1.0):
        center = np.asarray(center, dtype=float)
        if center.ndim != 1:
            raise ValueError(f"joint centring: center must be a vector, got shape {center.shape}")
        check_finite("joint_centring.center", center)
        weight = _weight("joint_centring.weight", weight)
        self.center = jnp.asarray(center)
        self.weight = jnp.asarray(float(weight))

    def potential(self, robot, q):
        return 0.5 * self.weight * jnp.sum((q - self.center) ** 2)

    def switched_off(self):
        """Weight 0: f = 0 and ψ = 0."""
        return eqx.tree_at(lambda s: s.weight, self, 0.0 * self.weight)


def subtask_potential(subtasks: tuple[AbstractSubtask, ...], robot: AbstractRobot, q) -> Float[Array, ""]:
    """Σ of the subtask potentials (zero for no subtasks)."""
    return sum((st.potential(robot, q) for st in subtasks), jnp.zeros((), q.dtype))


def null_space_velocity(subtasks: tuple[AbstractSubtask, ...], robot: AbstractRobot, q) -> Float[Array, " n"]:
    """ψ = −∇_q Σ f (eq. 13)."""
    if not subtasks:
        return jnp.zeros_like(q)
    return -jax.grad(lambda q_: subtask_potential(subtasks, robot, q_))(q)
