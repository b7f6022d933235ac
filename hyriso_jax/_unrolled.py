"""Arithmetic on unrolled quantities: Python lists of per-sample scalars (0-d arrays).

Under ``jax.vmap`` every scalar becomes one contiguous ``(B,)`` vector, so each operation is a
fully vectorised loop over the batch.  The same formulas on small ``(n, 2, n)`` arrays leave XLA
on CPU with tiny minor dimensions, reductions and broadcasts, which is much slower per state
(``experiments/benchmark.py``, model section); this module is the closed loop's hot path.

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


def stack(xs, like) -> jnp.ndarray:
    """A ``(k,)`` array (or nested lists → ``(k, m, …)``) with structural zeros materialised."""
    if isinstance(xs, (list, tuple)):
        return jnp.stack([stack(x, like) for x in xs])
    if is_zero(xs):
        return jnp.zeros(jnp.shape(like), jnp.result_type(like))
    return jnp.asarray(xs, jnp.result_type(like))


def barrier(tree):
    """Materialise the array leaves of ``tree`` once (structural zeros kept).

    Returns a tree of the same structure whose leaves equal the inputs exactly (``x + 0``), its
    derivative is the identity (forward and reverse mode).

    XLA on CPU fuses element-wise producers into every consumer, recomputing them: for a graph of
    shared scalars every output would recompute the whole graph.  ``lax.optimization_barrier``
    does not stop this on CPU (it is expanded before fusion); a reduction does: a value summed
    with zero over a pair axis is evaluated by XLA as one kernel writing one array.

    How the leaves are grouped into such kernels depends on the batch size (a ``custom_vmap``
    rule): unbatched they are stacked into one kernel, which keeps the kernel count, and so the
    per-kernel launch cost, low.  Under ``jax.vmap`` of a large batch the stacked form puts
    the batch axis first, (B, k), so every consumer reads its leaf with stride k, and the stack
    and the reduction go through slow generic kernels; one kernel per leaf is faster there, but
    slower on small batches, where the launch cost per kernel dominates.  So batches from
    ``_PER_LEAF_MIN_BATCH`` on get one kernel per leaf, smaller ones one stacked kernel with the
    batch axis last.
    """
    leaves, treedef = jax.tree.flatten(tree, is_leaf=is_zero)
    idx = [i for i, l in enumerate(leaves) if not is_zero(l)]
    if not idx:
        return tree
    out = _barrier(*(jnp.asarray(leaves[i]) for i in idx))
    for k, i in enumerate(idx):
        leaves[i] = out[k]
    return jax.tree.unflatten(treedef, leaves)


# the batch size from which `barrier` materialises each leaf in its own kernel (see `barrier`;
# a measured crossover of the two layouts on CPU)
_PER_LEAF_MIN_BATCH = 128


def _pair_sum(x, axis=0):
    """x + 0 as a reduction over a pair axis inserted at ``axis`` (exact; a fusion barrier)."""
    return jnp.sum(jnp.stack([x, jnp.zeros_like(x)], axis=axis), axis=axis)


def _stacked(*xs):
    """All of ``xs`` (equal shapes) materialised by one reduction kernel."""
    flat = _pair_sum(jnp.stack(xs))
    return tuple(flat[k] for k in range(len(xs)))


@jax.custom_batching.custom_vmap
def _barrier_values(*xs):
    return _stacked(*xs)


@_barrier_values.def_vmap
def _barrier_vmap(axis_size, in_batched, *xs):
    if axis_size >= _PER_LEAF_MIN_BATCH:
        return tuple(_pair_sum(x) for x in xs), tuple(in_batched)
    # stacked along a leading axis, so that the batch axis stays last: (k, B, ...)
    xs = [x if b else jnp.broadcast_to(x, (axis_size,) + x.shape) for x, b in zip(xs, in_batched)]
    return _stacked(*xs), (True,) * len(xs)


@jax.custom_jvp
def _barrier(*xs):
    return _barrier_values(*xs)


@_barrier.defjvp
def _barrier_jvp(primals, tangents):
    # the barrier is the identity: tangents go through the plain stacked form, which is linear
    # (and so transposable for reverse mode, which `custom_vmap` is not)
    return _barrier(*primals), _stacked(*tangents)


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


# --- small dense linear solves on unrolled scalars ---------------------------------------------
# Both are written out entry by entry, so that under ``jax.vmap`` every operation is one
# element-wise loop over the batch (no LAPACK call per member).  They are two factorisations for
# two kinds of matrix: the Cholesky one for symmetric positive definite matrices (the mass
# matrix, eq. 1), the LU one without pivoting for the non-symmetric but diagonally dominant
# Newton matrices of the implicit solver (``solvers.ESDIRK5``).


def cholesky_solve(M: list, b: list) -> list:
    """``[n]``: x with M x = b for ``[n][n]`` scalars M (symmetric positive definite; only the
    lower triangle is read) and ``[n]`` scalars b, by an unrolled Cholesky factorisation
    M = L Lᵀ and two triangular solves.  Structural zeros (``ZERO``) in M are skipped.  A
    non-positive pivot gives NaN (caught by the closed loop's terminal event)."""
    n = len(b)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = jnp.sqrt(sub(M[j][j], *(mul(L[j][k], L[j][k]) for k in range(j))))
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = mul(sub(M[i][j], *(mul(L[i][k], L[j][k]) for k in range(j))), inv)
    y = [None] * n
    for i in range(n):  # L y = b
        y[i] = sub(b[i], *(mul(L[i][k], y[k]) for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):  # Lᵀ x = y
        x[i] = sub(y[i], *(mul(L[k][i], x[k]) for k in range(i + 1, n))) / L[i][i]
    return x


def lu_factor(S: list) -> tuple:
    """Doolittle LU factorisation without pivoting of ``[k][k]`` scalars S (every entry an
    array scalar; no structural zeros), S = L U with L unit lower triangular.

    Returns ``(L, U, inv)``: L's entries below the diagonal, U's on and above it (the other
    entries are not meaningful) and ``inv[p] = 1 / U[p][p]``.  Without pivoting this needs
    non-zero leading principal minors, e.g. a diagonally dominant S."""
    k = len(S)
    U = [list(row) for row in S]
    L = [[None] * k for _ in range(k)]
    inv = [None] * k
    for p in range(k):
        inv[p] = 1.0 / U[p][p]
        for i in range(p + 1, k):
            L[i][p] = U[i][p] * inv[p]
            for j in range(p + 1, k):
                U[i][j] = U[i][j] - L[i][p] * U[p][j]
    return L, U, inv


def lu_solve(lu: tuple, b: list) -> list:
    """``[k]``: x with S x = b, for ``lu = lu_factor(S)`` and ``[k]`` scalars b."""
    L, U, inv = lu
    k = len(inv)
    z = []
    for i in range(k):  # L z = b
        zi = b[i]
        for j in range(i):
            zi = zi - L[i][j] * z[j]
        z.append(zi)
    x = [None] * k
    for i in reversed(range(k)):  # U x = z
        xi = z[i]
        for j in range(i + 1, k):
            xi = xi - U[i][j] * x[j]
        x[i] = xi * inv[i]
    return x
