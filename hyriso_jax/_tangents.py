"""Zero tangents carried as arrays, so that a forward-mode solve's loop takes fewer rounds.

JAX carries a tangent that is known to be zero as a *symbolic* zero.  ``jax.jvp`` of a
``while_loop`` then iterates: it transforms the loop body with the carries whose tangents are
not symbolic zeros, finds that the body makes more of them nonzero, and transforms it again,
until the set stops growing; ``jax.vmap`` (the tangent axis of ``jax.jacfwd``) does the same
for the batched carries, and so do the ``scan``s inside the body.  A closed-loop solve starts
from a state that does not depend on the gains, so every one of those loops runs about three
rounds, each one tracing the vector field again.  Giving the initial state a tangent of zeros
that already depends on the gains' tangents leaves two rounds of the solver's loop (diffrax's
saved state still joins in the first) and settles the scans inside it in their first call.

Measured on a CPU, where the tuner runs its samples one after another.  Where the samples are
vmapped, the zeros are not batched over them, so the fixpoint of the sample axis still
iterates as before.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.dtypes import float0


@jax.custom_jvp
def carried_tangents(y, anchor):
    """``y`` itself.  Under ``jax.jvp`` its tangent is that of ``y``, but not a symbolic zero
    whenever any input has a tangent: a leaf without one gets an array of zeros that depends on
    (and under ``jax.vmap`` is batched like) the tangents of ``anchor``'s floating-point leaves.

    The values are exactly those of ``y``'s own tangent (a select, no arithmetic).  What changes
    is that JAX then differentiates every function a leaf flows into, where it would skip the
    functions of leaves no tangent ever reaches.  For a state the gains do reach (the chain's
    q and q̇, the laws' estimates, the running costs) that work is done anyway.  A state they never
    reach, passing a point where a function of it has an infinite derivative (‖x‖ at x = 0),
    gives 0 · ∞ = NaN where the symbolic zero gave 0; reverse mode does not have this limit.

    y: a pytree of arrays (integer leaves keep their ``float0`` tangents).
    anchor: a list of floating-point arrays, e.g. ``eqx.filter(args, eqx.is_inexact_array)``'s
        leaves; the tangent is batched if any of theirs is.
    """
    return y


@carried_tangents.defjvp
def _carried_tangents_jvp(primals, tangents):
    y, anchor = primals
    dy, danchor = tangents
    # one scalar that depends on every tangent of the anchor (never used as a value)
    link = sum((jnp.sum(d).astype(jnp.float32) for d in danchor if d.dtype != float0), jnp.zeros((), jnp.float32))

    def carried(d):
        if d.dtype == float0:
            return d
        return jnp.where(True, d, link.astype(d.dtype))

    return y, jax.tree.map(carried, dy)
