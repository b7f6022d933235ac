"""Arithmetic on unrolled quantities: Python lists of per-sample scalars (0-d arrays).

Under ``jax.vmap`` every scalar becomes one contiguous ``(B,)`` vector, so each operation is a
fully vectorised loop over the batch.  The same formulas on small ``(n, 2, n)`` arrays leave XLA
on CPU with tiny minor dimensions, reductions and broadcasts: measured ~10× slower per state at
B = 1024 (``experiments/benchmark.py``, model section).

The Python float ``0.0`` stands for a *structural* zero (known when tracing): sums skip it and
products with it stay ``0.0``, so the sparsity of the chain costs nothing at run time.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

ZERO = 0.0


def is_zero(x) -> bool:
    """True for a structural zero (a Python number equal to 0)."""
    return isinstance(x, (int, float)) and x == 0


def add(*terms):
    """Sum of ``terms`` skipping structural zeros (``ZERO`` if none is left)."""
    out = ZERO
    for t in terms:
        if is_zero(t):
            continue
        out = t if is_zero(out) else out + t
    return out


def neg(x):
    return ZERO if is_zero(x) else -x


def sub(a, *terms):
    """``a − Σ terms`` skipping structural zeros."""
    return add(a, *(neg(t) for t in terms))


def mul(a, b):
    """``a * b`` with structural zeros and ones folded away."""
    if is_zero(a) or is_zero(b):
        return ZERO
    if isinstance(a, (int, float)) and a == 1:
        return b
    if isinstance(b, (int, float)) and b == 1:
        return a
    return a * b


def dot(a, b):
    """Σ_k a_k b_k over two equally long sequences."""
    return add(*(mul(x, y) for x, y in zip(a, b, strict=True)))


def lin(coeffs, xs):
    """Σ_k c_k x_k for static (NumPy/Python) coefficients ``coeffs``."""
    return add(*(mul(float(c), x) for c, x in zip(coeffs, xs, strict=True)))


def unstack(x, n: int | None = None) -> list:
    """The entries of a ``(n,)`` array as a list of scalars (static slices, no gather)."""
    n = x.shape[0] if n is None else n
    return [x[i] for i in range(n)]


def stack(xs, like) -> "jnp.ndarray":
    """A ``(k,)`` array (or nested lists → ``(k, m, …)``) with structural zeros materialised."""
    if isinstance(xs, (list, tuple)):
        return jnp.stack([stack(x, like) for x in xs])
    if is_zero(xs):
        return jnp.zeros(jnp.shape(like), jnp.result_type(like))
    return jnp.asarray(xs, jnp.result_type(like))


def barrier(tree):
    """Materialise the array leaves of ``tree`` once (structural zeros kept).

    XLA on CPU fuses element-wise producers into every consumer, recomputing them: for a graph of
    shared scalars every output recomputes the whole graph (measured: 27× the sines of the jaxpr
    in a closed loop with 17 outputs).  ``lax.optimization_barrier`` does not stop this on CPU
    (it is expanded before fusion); a reduction does: the leaves are stacked next to zeros and
    summed over that pair axis, which XLA evaluates as one kernel writing one array.
    """
    leaves, treedef = jax.tree.flatten(tree, is_leaf=is_zero)
    idx = [i for i, l in enumerate(leaves) if not is_zero(l)]
    if not idx:
        return tree
    flat = jnp.stack([jnp.asarray(leaves[i]) for i in idx])
    flat = jnp.sum(jnp.stack([flat, jnp.zeros_like(flat)]), axis=0)
    for k, i in enumerate(idx):
        leaves[i] = flat[k]
    return jax.tree.unflatten(treedef, leaves)


@jax.custom_jvp
def sincos(x):
    """``(sin x, cos x)`` computed once, materialised (:func:`barrier`); derivatives of every order
    reuse them (d sin = cos dx, d cos = −sin dx) instead of emitting new trigonometric calls."""
    return barrier((jnp.sin(x), jnp.cos(x)))


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)
