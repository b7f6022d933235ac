"""Solvers for the closed loop, as diffrax solvers: ``Tsit5`` (the default of every loop but the
robust one) and ``Adams`` (variable-step Adams–Bashforth–Moulton), and for the stiff robust loop
``ESDIRK5`` (its default, :meth:`hyriso_jax.controllers.RobustController.default_solver`) and the
Rosenbrock method ``Rodas4``.

``Tsit5`` is Tsitouras' 5(4) pair, diffrax's tableau, error estimate and dense output, with a
stage loop laid out for ``jax.vmap``.  ``Adams`` needs two evaluations of the vector field per
step against Tsit5's six, at somewhat more steps on the smooth loops, but its step sequence
is sensitive to rounding, which is why it is not the default; see its docstring.

The robust law's boundary layer (gain ρ/ε) puts closed-loop eigenvalues at −1e3 … −1e4, so
explicit solvers are stability-bound (a great many tiny steps), while diffrax's fully
implicit ones (Kvaerno5 with a Newton root finder) pay for a Jacobian and an LU factorisation
at every Newton iteration.  ``ESDIRK5`` keeps the implicit stages but needs one Jacobian and one
small unrolled factorisation per step.  A Rosenbrock method needs one Jacobian and one LU
factorisation per step and no iterations, but its order relies on an exact, smooth Jacobian;
across the robust law's switch at ‖Y₂ᵀs‖ = ε it is neither, probably why Rodas4 needs many
times ESDIRK5's steps on the robust loops (the benchmark's solvers section).

Every solver here is a ``diffrax.AbstractAdaptiveSolver``: ``step`` returns
``(y₁, error estimate, dense info, solver state, result)`` with y₁ and the error estimate of the
state's pytree structure.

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
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from . import _unrolled as _u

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



def _kvaerno5_tables():
    """Kværnø's ESDIRK 5(4) (BIT 44, 2004) from ``diffrax.Kvaerno5.tableau``, as dense arrays.

    7 stages, the first explicit, all others with the diagonal γ, stiffly accurate (y₁ is the
    last stage), A- and L-stable; the embedded order-4 solution is stage 6.  Returns
    ``(γ, A, c, b, b_err, P)``: ``A`` (7, 7) holds a_ij for j < i (the strictly lower part; the
    diagonal γ is applied separately), ``c`` (7,) the stage times, ``b`` (7,) the weights of
    y₁ = y₀ + h Σ b_j k_j, ``b_err`` (7,) those of y₁ − (stage 6), and ``P`` (7, 7) the stage
    predictors: row i combines the earlier stage derivatives into the first guess of stage i.
    """
    tab = diffrax.Kvaerno5.tableau
    f64 = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    gamma = float(tab.a_diagonal[1])
    if not np.all(f64(tab.a_diagonal)[1:] == gamma) or tab.a_diagonal[0] != 0:
        raise AssertionError("diffrax.Kvaerno5.tableau: expected an ESDIRK (explicit first stage, constant diagonal)")
    A, P = np.zeros((7, 7)), np.zeros((7, 7))
    for i, (row, pred) in enumerate(zip(tab.a_lower, tab.a_predictor)):
        A[i + 1, : len(row)] = f64(row)
        P[i + 1, : len(pred)] = f64(pred)
    c = np.concatenate([[0.0], f64(tab.c)])
    return gamma, A, c, f64(tab.b_sol), f64(tab.b_error), P


_KG, _KA, _KC, _KB, _KB_ERR, _KP = _kvaerno5_tables()


def _tsit5_tables():
    tab = diffrax.Tsit5.tableau
    a = np.zeros((7, 7))
    for i, row in enumerate(tab.a_lower):
        a[i + 1, : len(row)] = np.asarray(row, dtype=np.float64)
    c = np.concatenate([[0.0], np.asarray(tab.c, dtype=np.float64)])
    return a, c, np.asarray(tab.b_error, dtype=np.float64)


_T5_A, _T5_C, _T5_E = _tsit5_tables()


class Tsit5(diffrax.AbstractAdaptiveSolver):
    """Tsitouras' 5(4) pair (FSAL, 7 stages, order 5), the method of ``diffrax.Tsit5`` with the
    same tableau, error estimate and dense output, and a stage loop laid out for ``jax.vmap``.

    diffrax's generic Runge–Kutta step combines the stages by a matrix product of a tableau row
    with the stacked stage buffer.  Under ``vmap`` that buffer is (B, 7, n), so every stage
    copies it into the product's layout, a large share of the vmapped closed loop's kernel time
    on large batches.  Here the stages are a ``lax.fori_loop``
    with static bounds (a scan, reverse-mode differentiable, the vector field traced once) that
    writes stage i into its buffer slot and forms the next stage's input as an element-wise sum
    of the static slots.  The first stage re-uses f(t₁, y₁) of the previous step (FSAL); on the
    first step or after a jump it is evaluated under a ``lax.cond`` whose predicate is unbatched
    (true if any member of the batch needs it, as in diffrax), so a batch never evaluates the
    vector field twice per stage.  It takes the same steps as ``diffrax.Tsit5`` up to rounding;
    the gain is per step under ``vmap`` (none to speak of on a single solve).
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.Tsit5.interpolation_cls

    def order(self, terms):
        return 5

    def init(self, terms, t0, t1, y0, args):
        f = jax.eval_shape(terms.vf, t0, y0, args)
        return jnp.array(True), jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), f)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        first, f0 = solver_state
        # evaluate stage 0 if any member of a vmapped batch is on its first step or after a jump
        eval0 = eqxi.unvmap_any(first | made_jump)
        h = t1 - t0
        dtype = jnp.result_type(*jax.tree.leaves(y0))
        a, c = jnp.asarray(_T5_A, dtype), jnp.asarray(_T5_C, jnp.result_type(t0))
        ks0 = jax.tree.map(lambda f: jnp.zeros((7,) + f.shape, f.dtype).at[0].set((h * f).astype(f.dtype)), f0)

        def stage(i, carry):
            ks, _ = carry
            ai = a[i]
            yi = jax.tree.map(lambda y, k: y + sum(ai[j] * k[j] for j in range(6)), y0, ks)
            ti = jnp.where(i == 6, t1, t0 + c[i] * h)
            fi = jax.lax.cond((i == 0) & ~eval0, lambda: f0, lambda: terms.vf(ti, yi, args))
            return jax.tree.map(lambda k, f: k.at[i].set((h * f).astype(k.dtype)), ks, fi), fi

        ks, f1 = jax.lax.fori_loop(0, 7, stage, (ks0, f0))
        y1 = jax.tree.map(lambda y, k: y + sum(float(_T5_A[6, j]) * k[j] for j in range(6)), y0, ks)  # = stage 6's input
        y_error = jax.tree.map(lambda k: sum(float(_T5_E[j]) * k[j] for j in range(7)), ks)
        dense_info = dict(y0=y0, y1=y1, k=ks)
        return y1, y_error, dense_info, (jnp.array(False), f1), diffrax.RESULTS.successful


class Adams(diffrax.AbstractAdaptiveSolver):
    """Variable-step Adams–Bashforth–Moulton in PECE mode: predictor of order ``k``, corrector of
    order ``k + 1`` (local extrapolation), two evaluations of the vector field per step.

    Divided-difference form for variable steps (Hairer, Nørsett & Wanner, Solving ODEs I,
    2nd ed., Sec. III.5; the formulation of Shampine & Gordon's DE/STEP): with
    Φⱼ(n) = Πᵢ₌₀^{j−1}(tₙ − tₙ₋ᵢ₋₁) f[tₙ, …, tₙ₋ⱼ] and Φ*ⱼ(n) = βⱼ(n) Φⱼ(n),

        p = yₙ + h Σ_{j<k} gⱼ(n) Φ*ⱼ(n),            (Adams–Bashforth, order k)
        yₙ₊₁ = p + h g_k(n) Φ_k(n+1),  Φ_k(n+1) = f(tₙ₊₁, p) − Σ_{j<k} Φ*ⱼ(n),
        error estimate h (g_k − g_{k−1}) Φ_k(n+1)   (order k + 1 against order k),

    then f(tₙ₊₁, yₙ₊₁) starts the next step's differences.  The first step, and the first after
    a jump of the vector field (``made_jump``; the differences are discarded), is an explicit
    Euler step whose error is estimated against the trapezoidal rule (the same two evaluations:
    f(tₙ, yₙ) and f at the Euler point, which is then exactly f(tₙ₊₁, yₙ₊₁)); the order then
    rises by one per accepted step up to ``k``.  Every step evaluates the vector field exactly
    twice (one ``lax.fori_loop`` over the two, the vector field traced once), so the members of a
    vmapped batch never wait on one another within a step.  Dense output: cubic Hermite on
    (yₙ, yₙ₊₁, fₙ, fₙ₊₁).

    Why: on the smooth, non-stiff closed loops the step size is set by accuracy, and a step
    costs 2 evaluations instead of Tsit5's 6, at somewhat more steps and comparable accuracy
    against a tight reference solve.  Its stability region is small: not for the stiff robust
    loop.  Use it with a PI step-size controller (see ``simulation.step_size_controller``).
    Its step sequence is sensitive to rounding on the closed loop (see
    ``controllers.AbstractController.default_solver``): no step-size controller setting tried made the step count
    insensitive to a rounding-level change of q(0).
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation
    k: int = eqx.field(static=True, default=5)

    def __check_init__(self):
        if not 2 <= self.k <= 12:
            raise ValueError(f"Adams.k: the predictor order must be in 2..12, got {self.k}")

    def order(self, terms):
        return self.k + 1

    def init(self, terms, t0, t1, y0, args):
        f = jax.eval_shape(terms.vf, t0, y0, args)
        zeros = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), f)
        ts = jnp.zeros((self.k,), jnp.result_type(t0))
        return ts, (zeros,) * self.k, jnp.array(0)  # order 0: restart on the first step

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        K = self.k
        ts, phi, order = solver_state
        restart = (order == 0) | made_jump
        h = t1 - t0
        # β_j(n) = Π_{i<j} (t_{n+1} − t_{n−i}) / (t_n − t_{n−i−1}) and g_j(n) = c_{j,1}, where
        # c_{0,q} = 1/q, c_{j,q} = c_{j−1,q} − c_{j−1,q+1} h / (t_{n+1} − t_{n−j+1}); on a restart
        # the past times are dummies (distinct, unused)
        ts = jnp.where(restart, t0 - h * jnp.arange(K, dtype=ts.dtype), ts)
        k = jnp.where(restart, 1, order)
        T = [t1] + [ts[i] for i in range(K)]
        beta = [jnp.ones_like(h)]
        for j in range(1, K):
            beta.append(beta[-1] * (T[0] - T[j]) / (T[1] - T[j + 1]))
        c = [1.0 / q for q in range(1, K + 2)]
        g = [c[0]]
        for j in range(1, K + 1):
            r = h / (T[0] - T[j])
            c = [c[i] - c[i + 1] * r for i in range(len(c) - 1)]
            g.append(c[0])
        g_k = sum(jnp.where(k == j, g[j], 0.0) for j in range(1, K + 1))
        g_km1 = sum(jnp.where(k == j + 1, g[j], 0.0) for j in range(K))
        cast = lambda x, like: x.astype(like.dtype)  # noqa: E731

        # Φ*_j(n) of the active orders j < k (zero above)
        star = [jax.tree.map(lambda p: jnp.where(j < k, cast(beta[j] * p, p), 0.0), phi[j]) for j in range(K)]
        pred = jax.tree.map(lambda y, *s: y + cast(h * sum(g[j] * s[j] for j in range(K)), y), y0, *star)

        def corrector(fp):
            phik = jax.tree.map(lambda f, *s: f - sum(s), fp, *star)
            return phik, jax.tree.map(lambda p, d: p + cast(h * g_k * d, p), pred, phik)

        def euler(f0):
            return jax.tree.map(lambda y, f: y + cast(h * f, y), y0, f0)

        def evaluation(i, F):
            # evaluation 0: f(t_{n+1}, p), or f(t_n, y_n) on a restart;
            # evaluation 1: f(t_{n+1}, y_{n+1}) of the corrected, or the Euler, value
            yi = jax.tree.map(lambda a, b, cc, d: jnp.where(i == 0, jnp.where(restart, a, b), jnp.where(restart, cc, d)),
                              y0, pred, euler(F[0]), corrector(F[0])[1])
            ti = jnp.where((i == 0) & restart, t0, t1)
            fi = terms.vf(ti, yi, args)
            return jax.tree.map(lambda a, b: jnp.where(i == 0, b, a), F[0], fi), fi

        zeros = jax.tree.map(jnp.zeros_like, phi[0])
        F0, F1 = jax.lax.fori_loop(0, 2, evaluation, (zeros, zeros))
        phik, yc = corrector(F0)
        f0 = jax.tree.map(lambda a, b: jnp.where(restart, a, b), F0, phi[0])
        y1 = jax.tree.map(lambda a, b: jnp.where(restart, a, b), euler(F0), yc)
        y_error = jax.tree.map(lambda d, a, b: jnp.where(restart, cast(0.5 * h * (b - a), a), cast(h * (g_k - g_km1) * d, d)),
                               phik, F0, F1)
        # the next step's differences: Φ_0(n+1) = f_{n+1}, Φ_{j+1}(n+1) = Φ_j(n+1) − Φ*_j(n)
        # (Φ*_0(n) = f_n, which on a restart is the first evaluation)
        star[0] = jax.tree.map(lambda a, b: jnp.where(restart, a, b), F0, star[0])
        new = [F1]
        for j in range(K - 1):
            new.append(jax.tree.map(lambda a, b: a - b, new[-1], star[j]))
        ts_new = jnp.concatenate([jnp.asarray(t1, ts.dtype)[None], ts[:-1]])
        state = (ts_new, tuple(new), jnp.minimum(k + 1, K))
        dense_info = dict(y0=y0, y1=y1, k0=jax.tree.map(lambda f: cast(h * f, f), f0),
                          k1=jax.tree.map(lambda f: cast(h * f, f), F1))
        return y1, y_error, dense_info, state, diffrax.RESULTS.successful


def _second_order_flatten(y):
    """``(x = [q, q̇, rest], unflatten, n)`` for a state dict with ``d q/dt = q̇``."""
    if not (isinstance(y, dict) and "q" in y and "qd" in y and jnp.shape(y["q"]) == jnp.shape(y["qd"])):
        raise TypeError("ESDIRK5: the state must be a dict with equally shaped 'q' and 'qd' entries and "
                        "d q/dt = qd (the closed loop's state); use 'kvaerno5' for a general ODE")
    rest = {k: v for k, v in y.items() if k not in ("q", "qd")}
    flat_rest, unravel_rest = ravel_pytree(rest)
    n = y["q"].shape[0]
    x = jnp.concatenate([y["q"], y["qd"], flat_rest.astype(y["q"].dtype)])

    def unflatten(x):
        return {"q": x[:n], "qd": x[n:2 * n], **unravel_rest(x[2 * n:])}

    return x, unflatten, n


def _flat_field(vf, unflatten, t, x, args):
    """The closed loop's vector field on the flat state ``x = [q, q̇, rest]``."""
    return _second_order_flatten(vf(t, unflatten(x), args))[0]


@eqx.filter_custom_jvp
def _value_and_frozen_jacobian(vf, t0, x0, args, *, unflatten, n):
    """``(f(t₀, x₀), G)``: the vector field at the step's start and its Jacobian's rows of q̈ (and
    Θ̂̇), ``G: Float[Array, "N-n N"]``, by forward differences, f at x₀ and at x₀ + δᵢeᵢ (cheaper to
    run and to compile than jacfwd's JVPs).  The states one after the other (a scan), not
    vmapped: it compiles faster, and under a vmapped batch the N perturbed copies of every
    member's state would no longer fit the caches.

    G only sets the Newton iteration's contraction, not the solution it converges to, so it
    carries no derivative: the JVP rule differentiates f(t₀, x₀) alone.  Without the rule, a
    forward-mode solve would carry every tangent through all N + 1 evaluations of the scan, and
    drop N of them.  ``vf`` is an argument like the others: a vector field that is a module
    holding differentiated parameters gets their tangents too."""
    delta = jnp.sqrt(jnp.finfo(x0.dtype).eps) * jnp.maximum(jnp.abs(x0), 1.0)
    delta = (x0 + delta) - x0  # the step actually taken in floating point
    X = jnp.concatenate([x0[None], x0[None] + jnp.diag(delta)])
    F = jax.lax.map(lambda x: _flat_field(vf, unflatten, t0, x, args), X)
    f0 = F[0]
    return f0, ((F[1:, n:] - f0[None, n:]) / delta[:, None]).T


@_value_and_frozen_jacobian.def_jvp
def _value_and_frozen_jacobian_jvp(primals, tangents, *, unflatten, n):
    out = _value_and_frozen_jacobian(*primals, unflatten=unflatten, n=n)
    leaves, treedef = jax.tree.flatten(primals)
    dots = treedef.flatten_up_to(tangents)
    moving = [i for i, d in enumerate(dots) if d is not None]

    def field(*moved):
        inputs = list(leaves)
        for i, v in zip(moving, moved, strict=True):
            inputs[i] = v
        vf, t0, x0, args = jax.tree.unflatten(treedef, inputs)
        return _flat_field(vf, unflatten, t0, x0, args)

    _, f0_dot = jax.jvp(field, [leaves[i] for i in moving], [dots[i] for i in moving])
    return out, (f0_dot, None)


class ESDIRK5(diffrax.AbstractAdaptiveSolver):
    """Kværnø's ESDIRK 5(4) (the tableau of ``diffrax.Kvaerno5``) with a simplified Newton
    iteration that exploits the closed loop's second-order structure, for the stiff robust loop.

    * One Jacobian per step (forward differences of the vector field at the step's start, one
      state after the other; only the rows of q̈ and Θ̂̇ are used, since ``∂q̇/∂(q, q̇) = (0, I)``).
      It carries no derivative: differentiated in either mode, the step is the exact derivative
      of its Newton iterations with the Jacobian held fixed.
    * The Newton matrix ``W = I − hγJ`` is never formed: eliminating Δq = r_q + hγ Δq̇ leaves a
      system in (Δq̇, ΔΘ̂) only (4 × 4 for the paper robot under the robust law), factorised
      once per step by the unrolled LU of :func:`hyriso_jax._unrolled.lu_factor` (no LAPACK
      call, vectorised under ``vmap``).
    * A fixed number of iterations per stage (``lax.fori_loop`` with static bounds, i.e. a scan,
      inside a ``lax.scan`` over the stages): no batched while-loop, reverse-mode differentiable.
      A stage that has not converged by then rejects the step and the controller retries with
      a smaller one (with a constant step size the solve stops with a non-convergence result).
      Not converged: the contraction rate θ ≥ 1, or the estimated remaining error θ/(1−θ)·‖Δ‖
      above ``kappa`` in the step-size controller's error norm, unless the last correction
      ‖Δ‖ is already below max(κ/1000, 10·ε_mach/rtol).
    * The default κ = 10 is loose by the usual standards (0.01–0.1): near the robust law's
      switch ‖Y₂ᵀs‖ = ε the Jacobian changes abruptly and the iteration contracts slowly, and a
      strict κ rejects many good steps: on the robust circle a smaller κ multiplied the step
      count while every setting stayed about equally close to a tight reference solve.
    * The error estimate ``W⁻¹(y₁ − ŷ₁)`` (``filter_error``) keeps the stiff components from
      inflating it (Hairer & Wanner, Solving ODEs II, Sec. IV.8).

    ``rtol``/``atol`` scale the Newton convergence test and should match the step-size
    controller's.  The state must be ``{"q", "qd", ...}`` with ``d q/dt = qd``.
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation
    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-8)
    newton_iterations: int = eqx.field(static=True, default=3)
    kappa: float = eqx.field(static=True, default=10.0)
    filter_error: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        if self.newton_iterations < 2:
            raise ValueError(f"ESDIRK5.newton_iterations: need at least 2 (the convergence test compares the last "
                             f"two corrections), got {self.newton_iterations}")

    def order(self, terms):
        return 5

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump  # f(t₀, y₀) comes with the Jacobian at every step
        x0, unflatten, n = _second_order_flatten(y0)
        dtype = x0.dtype
        h = jnp.asarray(t1 - t0, dtype)
        hg = h * _KG

        def f(t, x):
            return _flat_field(terms.vf, unflatten, t, x, args)

        f0, G = _value_and_frozen_jacobian(terms.vf, t0, x0, args, unflatten=unflatten, n=n)  # G: no tangent
        Gq, Gr = G[:, :n], G[:, n:]
        k = Gr.shape[0]
        S = jnp.eye(k, dtype=dtype) - hg * Gr - (hg * hg) * jnp.pad(Gq, ((0, 0), (0, k - n)))
        lu = _u.lu_factor([[S[i, j] for j in range(k)] for i in range(k)])

        def solve(r):  # W d = r with W = I − hγJ, J = [[0, I, 0], G]
            r_q, r_r = r[:n], r[n:]
            rhs = r_r + hg * jnp.sum(Gq * r_q, axis=1)
            d_r = jnp.stack(_u.lu_solve(lu, [rhs[i] for i in range(k)]))
            return jnp.concatenate([r_q + hg * d_r[:n], d_r])

        scale = self.atol + self.rtol * jnp.abs(x0)
        # the convergence measure only decides accept/reject: no gradient (and no 0·∞ at a zero update)
        rms = lambda v: jnp.sqrt(jnp.mean((jax.lax.stop_gradient(v) / scale) ** 2))  # noqa: E731
        A, P, C = (jnp.asarray(a, dtype) for a in (_KA, _KP, _KC))
        # corrections this small count as converged even if they no longer contract: κ/1000, or
        # the rounding floor of the dtype at this rtol (as RADAU5's 10·uround/rtol; in float32 at
        # small rtol the iteration stagnates above κ/1000 for the default κ)
        floor = max(1e-3 * self.kappa, 10 * float(jnp.finfo(dtype).eps) / self.rtol)

        def stage(carry, i):
            K, ok = carry
            base = x0 + h * jnp.sum(A[i][:, None] * K, axis=0)
            ti = jnp.where(C[i] == 1, t1, t0 + C[i] * h)  # exactly t₁ for c = 1 (a step may end at a jump)

            def newton(_, c):
                kk, eta_prev, eta = c
                d = -solve(kk - f(ti, base + hg * kk))
                return kk + d, eta, rms(hg * d)

            k0 = jnp.sum(P[i][:, None] * K, axis=0)
            inf = jnp.asarray(jnp.inf, dtype)
            kk, eta_prev, eta = jax.lax.fori_loop(0, self.newton_iterations, newton, (k0, inf, inf))
            theta = eta / eta_prev
            converged = (eta <= floor) | ((theta < 1) & (eta * theta / (1 - theta) <= self.kappa))
            return (K.at[i].set(kk), ok & converged), None

        K0 = jnp.zeros((7, x0.shape[0]), dtype).at[0].set(f0)
        (K, ok), _ = jax.lax.scan(stage, (K0, jnp.asarray(True)), jnp.arange(1, 7))
        y1 = x0 + h * jnp.sum(jnp.asarray(_KB, dtype)[:, None] * K, axis=0)
        err = h * jnp.sum(jnp.asarray(_KB_ERR, dtype)[:, None] * K, axis=0)
        if self.filter_error:
            err = solve(err)
        err = jnp.where(ok, err, jnp.inf)  # not converged: reject the step
        f1 = K[6]  # stiffly accurate: the last stage derivative approximates f(t₁, y₁)
        y0_t, y1_t = unflatten(x0), unflatten(y1)
        dense = dict(y0=y0_t, y1=y1_t, k0=unflatten(h * f0), k1=unflatten(h * f1))
        # a rejected step's result is ignored by diffrax; an accepted one that did not converge
        # (only possible with a constant step size) ends the solve instead of passing silently
        result = diffrax.RESULTS.where(ok, diffrax.RESULTS.successful,
                                       diffrax.RESULTS.promote(optx.RESULTS.nonlinear_divergence))
        return y1_t, unflatten(err), dense, None, result
