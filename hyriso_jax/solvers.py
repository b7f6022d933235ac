"""A linearly implicit (Rosenbrock) solver for the stiff robust loop, as a diffrax solver.

The robust law's boundary layer (gain ρ/ε) puts closed-loop eigenvalues at −1e3 … −1e4, so
explicit solvers are stability-bound (tens of thousands of tiny steps), while fully implicit
ones (Kvaerno5 with a Newton root finder) pay for nonlinear iterations at every stage.  A
Rosenbrock method needs one Jacobian and one LU factorisation per step and no iterations.

``Rodas4`` is the 6-stage, order-4, stiffly accurate and L-stable method of Hairer & Wanner
(Solving ODEs II, 2nd ed., Sec. IV.7, coefficients of their code RODAS), with its embedded
order-3 error estimate and cubic Hermite dense output (the value f(t₁, y₁) it needs is reused as
the next step's first stage, FSAL-style).  The Jacobian is taken by forward-mode autodiff of the
vector field (``jax.jacfwd``) on the flattened state.

Stage i (W = I/(hγ) − ∂f/∂y, both at the step's start):
    W kᵢ = f(t₀ + cᵢh, y₀ + Σⱼ aᵢⱼkⱼ) + Σⱼ (Cᵢⱼ/h) kⱼ + dᵢ h ∂f/∂t,
    y₁ = y₀ + Σ aₛⱼkⱼ + kₛ,  error estimate kₛ.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

_GAMMA = 0.25
_A = np.array(
    [
        [0, 0, 0, 0, 0],
        [1.544, 0, 0, 0, 0],
        [0.9466785280815826, 0.2557011698983284, 0, 0, 0],
        [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0, 0],
        [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0],
        [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0],
    ]
)
_C = np.array(
    [
        [0, 0, 0, 0, 0],
        [-5.6688, 0, 0, 0, 0],
        [-2.430093356833875, -0.2063599157091915, 0, 0, 0],
        [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0, 0],
        [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0],
        [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054],
    ]
)
_c = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])
_d = np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0])


class Rodas4(diffrax.AbstractAdaptiveSolver):
    """Rosenbrock method RODAS (order 4, embedded order 3, L-stable), for stiff ODEs."""

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return terms.vf(t0, y0, args)  # f(t₀, y₀), carried between steps

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        flat0, unravel = ravel_pytree(y0)
        dtype = flat0.dtype
        h = jnp.asarray(t1 - t0, dtype)

        def f(t, x):
            return ravel_pytree(terms.vf(t, unravel(x), args))[0]

        # f at the start: reuse the previous step's end value unless the field jumped at t0
        f0 = jax.lax.cond(made_jump, lambda: f(t0, flat0), lambda: ravel_pytree(solver_state)[0].astype(dtype))
        jac = jax.jacfwd(lambda x: f(t0, x))(flat0)
        dfdt = jax.jvp(lambda t: f(t, flat0), (jnp.asarray(t0, dtype),), (jnp.ones((), dtype),))[1]
        n = flat0.shape[0]
        W = jnp.eye(n, dtype=dtype) / (h * _GAMMA) - jac
        lu = jax.scipy.linalg.lu_factor(W)
        ks = []
        for i in range(6):
            x = flat0
            rhs_c = jnp.zeros_like(flat0)
            for j in range(i):
                x = x + _A[i, j] * ks[j]
                rhs_c = rhs_c + (_C[i, j] / h) * ks[j]
            fi = f0 if i == 0 else f(t0 + _c[i] * h, x)
            ks.append(jax.scipy.linalg.lu_solve(lu, fi + rhs_c + (_d[i] * h) * dfdt))
        y1 = flat0
        for j in range(5):
            y1 = y1 + _A[5, j] * ks[j]
        y1 = y1 + ks[5]
        err = ks[5]
        f1 = f(t1, y1)
        y1_t, err_t = unravel(y1), unravel(err)
        dense = dict(y0=y0, y1=y1_t, k0=unravel(h * f0), k1=unravel(h * f1))
        return y1_t, err_t, dense, unravel(f1), diffrax.RESULTS.successful
