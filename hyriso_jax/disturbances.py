"""External tip forces F(t) acting on the plant.

By default F enters the physical dynamics (eq. 1) as ``+ J(q)ᵀ F``; with ``entry="scaled"`` it
enters the scaled dynamics (eq. 2) instead, i.e. ``+ A J(q)ᵀ F`` in eq. (1) (the paper does not
say which it used).
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

ENTRIES = ("physical", "scaled")


class TipForce(eqx.Module):
    """Base class: a tip force ``F(t) -> (2,)`` and the times where it jumps."""

    entry: str = eqx.field(static=True, default="physical", kw_only=True)

    def __call__(self, t: Float[Array, ""]) -> Float[Array, " 2"]:
        raise NotImplementedError

    def breakpoints(self) -> Float[Array, " k"]:
        return jnp.zeros((0,))

    def __check_init__(self):
        if self.entry not in ENTRIES:
            raise ValueError(f"disturbance.entry: unknown {self.entry!r}; allowed: {list(ENTRIES)}")


class StepForce(TipForce):
    """A constant force switched on at ``onset`` (paper: F = [−2, 1] N from t = 8 s)."""

    force: Float[Array, " 2"]
    onset: Float[Array, ""]

    def __init__(self, force=(-2.0, 1.0), onset=8.0, *, entry="physical"):
        self.force = jnp.asarray(force, dtype=float)
        self.onset = jnp.asarray(onset, dtype=float)
        self.entry = entry

    def __call__(self, t):
        return jnp.where(t >= self.onset, 1.0, 0.0) * self.force

    def breakpoints(self):
        return self.onset[None]


class ForceFunction(TipForce):
    """A general time-dependent force from a JAX-traceable callable ``fn(t) -> (2,)``.

    ``jumps`` lists the times where ``fn`` is discontinuous (for the step-size controller).
    Numeric parameters that should be vmapped or differentiated belong in an ``eqx.Module``
    passed as ``fn``.
    """

    fn: Callable
    jumps: Float[Array, " k"]

    def __init__(self, fn, jumps=(), *, entry="physical"):
        self.fn = fn
        self.jumps = jnp.asarray(jumps, dtype=float).reshape(-1)
        self.entry = entry

    def __call__(self, t):
        return jnp.asarray(self.fn(t))

    def breakpoints(self):
        return self.jumps
