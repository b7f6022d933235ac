"""Disturbances acting on the plant: external tip forces F(t).

A disturbance is an :class:`AbstractDisturbance`: the closed loop adds its
:meth:`~AbstractDisturbance.joint_forces` to the right side of eq. (1).  The built-in tip
forces (:class:`StepForce`, :class:`ForceFunction`, final) enter the physical dynamics (eq. 1)
as ``+ J(q)ᵀ F`` by default; with ``entry="scaled"`` they enter the scaled dynamics (eq. 2)
instead, i.e. ``+ A J(q)ᵀ F`` in eq. (1) (the paper does not say which it used).
"""


import abc
from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
from equinox import AbstractVar
from jaxtyping import Array, Float

from .robot import check_finite

ENTRIES = ("physical", "scaled")


class AbstractDisturbance(eqx.Module):
    """A disturbance on the plant: generalised forces added to the right side of eq. (1).

    Subclass it and implement :meth:`joint_forces`; override :meth:`breakpoints` if the
    disturbance jumps (the step-size controller then steps onto those times).
    """

    @abc.abstractmethod
    def joint_forces(self, t: Float[Array, ""], J: list, gains: list) -> list:
        """The generalised forces (``n`` scalars) at time t, given the tip Jacobian J (``[d][n]``
        scalars) and the actuator gains A (``n`` scalars, the diagonal of A)."""

    def breakpoints(self) -> Float[Array, " k"]:
        """Times at which the disturbance jumps (none here)."""
        return jnp.zeros((0,))

    def switched_off(self) -> "AbstractDisturbance | None":
        """A copy of the same structure (pytree and static fields) that exerts no force and has no
        breakpoint inside any horizon, so that a scenario without a disturbance can run on the
        compiled program of one with it; None if there is no such copy (the default)."""
        return None


class AbstractTipForce(AbstractDisturbance):
    """A tip force ``F(t)`` (``d``: 2 planar, 3 spatial) entering eq. (1) as ``Jᵀ F`` (``entry="physical"``) or eq. (2)
    as ``Jᵀ F``, i.e. ``A Jᵀ F`` in eq. (1) (``entry="scaled"``)."""

    entry: AbstractVar[str]

    @abc.abstractmethod
    def __call__(self, t: Float[Array, ""]) -> Float[Array, " d"]:
        """F(t)."""

    def joint_forces(self, t, J, gains):
        F = self(t)
        if F.shape != (len(J),):
            raise ValueError(f"disturbance: a tip force of shape {F.shape} on a task space of dimension {len(J)}")
        if len(J) == 2:
            JtF = [J[0][j] * F[0] + J[1][j] * F[1] for j in range(len(gains))]
        else:
            JtF = [sum((J[c][j] * F[c] for c in range(1, len(J))), J[0][j] * F[0]) for j in range(len(gains))]
        return JtF if self.entry == "physical" else [gains[j] * JtF[j] for j in range(len(gains))]

    def __check_init__(self):
        if self.entry not in ENTRIES:
            raise ValueError(f"disturbance.entry: unknown {self.entry!r}; allowed: {list(ENTRIES)}")


class StepForce(AbstractTipForce):
    """A constant force switched on at ``onset`` (paper: F = [−2, 1] N from t = 8 s)."""

    force: Float[Array, " d"]
    onset: Float[Array, ""]
    entry: str = eqx.field(static=True)

    def __init__(self, force=(-2.0, 1.0), onset=8.0, *, entry="physical"):
        check_finite("disturbance.force", force)
        check_finite("disturbance.onset", onset)
        self.force = jnp.asarray(force, dtype=float)
        self.onset = jnp.asarray(onset, dtype=float)
        self.entry = entry

    def __call__(self, t):
        return jnp.where(t >= self.onset, 1.0, 0.0) * self.force

    def breakpoints(self):
        return self.onset[None]

    def switched_off(self):
        """F = 0 from t = +inf (no breakpoint: the step-size controller steps as without a force)."""
        return eqx.tree_at(lambda d: (d.force, d.onset), self, (0.0 * self.force, jnp.full_like(self.onset, jnp.inf)))


class ForceFunction(AbstractTipForce):
    """A general time-dependent force from a JAX-traceable callable ``fn(t) -> (d,)``.

    ``jumps`` lists the times where ``fn`` is discontinuous (for the step-size controller).
    Numeric parameters that should be vmapped or differentiated belong in an ``eqx.Module``
    passed as ``fn``.
    """

    fn: Callable
    jumps: Float[Array, " k"]
    entry: str = eqx.field(static=True)

    def __init__(self, fn, jumps=(), *, entry="physical"):
        check_finite("disturbance.jumps", jumps)
        self.fn = fn
        self.jumps = jnp.asarray(jumps, dtype=float).reshape(-1)
        self.entry = entry

    def __call__(self, t):
        return jnp.asarray(self.fn(t))

    def breakpoints(self):
        return self.jumps
