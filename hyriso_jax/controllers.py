"""Task-space controllers (Sec. III): the reference velocity and sliding variable (eq. 3), the
passivity-based law (eq. 6) and its adaptive (eq. 8) and robust (eqs. 9, 12) variants.

Every controller is an :class:`AbstractController`: the closed loop
(:mod:`hyriso_jax.simulation`) computes the task-space reference signals of eq. (3) from the
controller's Λ and pseudo-inverse settings, then calls :meth:`AbstractController.control` for
the actuator input ``p`` and the rate of the controller's own state (Θ̂ for the adaptive law).
Write your own controller by subclassing :class:`AbstractController` (or
:class:`AbstractPassivityController` for a law of the form of eq. 6); the built-in ones are
final.

Gains are array leaves (vmappable, differentiable, never a cause of recompilation); the class
and ``feedforward`` are static.
"""


import abc
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from equinox import AbstractVar
from jaxtyping import Array, Float, PyTree

from . import _unrolled as _u
from .kinematics import ChainKinematics
from .parameters import regressor_transpose_times, regressor_unrolled, theta
from .plant import loop_model
from .references import AbstractReference, reference_velocity
from .robot import AbstractRobot
from .solvers import ESDIRK5, Tsit5
from .subtasks import AbstractSubtask, null_space_velocity


def _as_matrix(x, n: int, name: str) -> Array:
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        return jnp.asarray(x * np.eye(n))
    if x.shape == (n,):
        return jnp.asarray(np.diag(x))
    if x.shape == (n, n):
        return jnp.asarray(x)
    raise ValueError(f"{name}: expected a scalar, a ({n},) diagonal or a ({n}, {n}) matrix, got shape {x.shape}")


def _leaf(x) -> Array:
    return jnp.asarray(np.asarray(x, dtype=float))


def _check_finite(name: str, x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"controller.{name}: must be finite, got {x.tolist()}")
    return x


def _positive_definite(name: str, m: Array) -> Array:
    vals = np.linalg.eigvalsh(np.asarray(m))
    if np.any(vals <= 0):
        raise ValueError(f"controller.{name}: must be positive (definite), got eigenvalues {vals.tolist()}")
    return m


def _diagonal(name: str, x, n: int) -> Array:
    x = _check_finite(name, x)
    if x.ndim > 1 or (x.ndim == 1 and x.shape != (n,)):
        raise ValueError(f"controller.{name}: expected a scalar or {n} numbers (diagonal), got shape {x.shape}")
    x = np.broadcast_to(x, (n,))
    if np.any(x <= 0):
        raise ValueError(f"controller.{name}: must be positive, got {x.tolist()}")
    return _leaf(x)


def _nonnegative(name: str, x) -> Array:
    x = _check_finite(name, x)
    if x.ndim != 0 or x < 0:
        raise ValueError(f"controller.{name}: expected a number >= 0, got {x.tolist()}")
    return _leaf(x)


def _positive(name: str, x) -> Array:
    x = _check_finite(name, x)
    if x.ndim != 0 or x <= 0:
        raise ValueError(f"controller.{name}: expected a number > 0, got {x.tolist()}")
    return _leaf(x)


def _theta0(x, robot: AbstractRobot) -> Array:
    beta = robot.structure.n_theta
    x = _check_finite("theta0", x)
    if x.ndim > 1 or (x.ndim == 1 and x.shape != (beta,)):
        raise ValueError(f"controller.theta0: expected a scalar or {beta} numbers (Θ₂ of this robot), got shape {x.shape}")
    return _leaf(np.broadcast_to(x, (beta,)))


# --- the sliding variable (eq. 3) ----------------------------------------------------------------


def damped_pinv(J: Float[Array, "d n"], threshold, max_damping):
    """``(J⁺, σ_min(J), μ²)``: ``J⁺ = Jᵀ(JJᵀ + μ²I)⁻¹`` with ``μ² = μ_max² (1 − (σ_min/σ₀)²)``
    while σ_min(J) < σ₀ = ``threshold`` and 0 otherwise (σ₀ = 0: the plain J⁺)."""
    d, n = J.shape[-2:]
    Jp, smin, mu2 = damped_pinv_unrolled([[J[c, j] for j in range(n)] for c in range(d)], threshold, max_damping)
    return _u.stack(Jp, J[0, 0]), smin, mu2


def damped_pinv_unrolled(J: list, threshold, max_damping):
    """:func:`damped_pinv` on ``[d][n]`` scalars (d = 2 or 3); J⁺ as ``[n][d]`` scalars.

    σ_min² is the smaller eigenvalue of G = JJᵀ; in float32 it is det G / λ_max with det G the
    sum of the squared 2 × 2 minors of J (Cauchy–Binet), since the difference
    (a + c)/2 − half-gap cancels to ~ε‖J‖² (σ_min below ~1e-3 would be noise there)."""
    if len(J) == 3:
        return _damped_pinv_3(J, threshold, max_damping)
    a, b, c = _u.dot(J[0], J[0]), _u.dot(J[0], J[1]), _u.dot(J[1], J[1])  # G = J Jᵀ
    dtype = jnp.result_type(a)
    tiny = max(1e-300, float(jnp.finfo(dtype).tiny))  # keeps sqrt differentiable at 0 (1e-300 is 0 in float32)
    half_gap = jnp.sqrt(jnp.maximum(0.25 * (a - c) ** 2 + b * b, tiny))
    if jnp.finfo(dtype).bits >= 64:
        lam_min = jnp.maximum(0.5 * (a + c) - half_gap, 0.0)
    else:
        n = len(J[0])
        det = _u.add(*(_u.mul(m, m) for m in (_u.sub(_u.mul(J[0][i], J[1][j]), _u.mul(J[0][j], J[1][i]))
                                              for i in range(n) for j in range(i + 1, n))))
        lam_min = det / jnp.maximum(0.5 * (a + c) + half_gap, tiny)
    smin = jnp.sqrt(jnp.maximum(lam_min, tiny))
    safe_thr = jnp.where(threshold > 0, threshold, 1.0)
    mu2 = jnp.where(smin < threshold, max_damping**2 * (1.0 - (smin / safe_thr) ** 2), 0.0)
    a, c = a + mu2, c + mu2
    inv_det = 1.0 / (a * c - b * b)
    g00, g01, g11 = c * inv_det, -b * inv_det, a * inv_det  # (JJᵀ + μ²I)⁻¹
    Jp = [[J[0][j] * g00 + J[1][j] * g01, J[0][j] * g01 + J[1][j] * g11] for j in range(len(J[0]))]
    return Jp, smin, mu2


def _damped_pinv_3(J: list, threshold, max_damping):
    """:func:`damped_pinv_unrolled` for a ``[3][n]`` Jacobian (a spatial position task).

    σ_min² is the smallest eigenvalue of the symmetric G = JJᵀ in closed form (the trigonometric
    solution of its characteristic cubic, with the cosine's argument kept inside (−1, 1) so that
    derivatives stay finite at repeated eigenvalues); (G + μ²I)⁻¹ by the adjugate."""
    G = [[_u.dot(J[i], J[k]) for k in range(3)] for i in range(3)]
    dtype = jnp.result_type(G[0][0])
    tiny = max(1e-300, float(jnp.finfo(dtype).tiny))
    eps = float(jnp.finfo(dtype).eps)
    m = (G[0][0] + G[1][1] + G[2][2]) / 3.0
    off = G[0][1] ** 2 + G[0][2] ** 2 + G[1][2] ** 2
    p = jnp.sqrt(jnp.maximum(((G[0][0] - m) ** 2 + (G[1][1] - m) ** 2 + (G[2][2] - m) ** 2 + 2.0 * off) / 6.0, tiny))
    B = [[(G[i][k] - (m if i == k else 0.0)) / p for k in range(3)] for i in range(3)]
    det_b = (B[0][0] * (B[1][1] * B[2][2] - B[1][2] * B[2][1]) - B[0][1] * (B[1][0] * B[2][2] - B[1][2] * B[2][0])
             + B[0][2] * (B[1][0] * B[2][1] - B[1][1] * B[2][0]))
    r = jnp.clip(0.5 * det_b, -1.0 + 8 * eps, 1.0 - 8 * eps)
    lam_min = jnp.maximum(m + 2.0 * p * jnp.cos(jnp.arccos(r) / 3.0 + 2.0 * np.pi / 3.0), 0.0)
    smin = jnp.sqrt(jnp.maximum(lam_min, tiny))
    safe_thr = jnp.where(threshold > 0, threshold, 1.0)
    mu2 = jnp.where(smin < threshold, max_damping**2 * (1.0 - (smin / safe_thr) ** 2), 0.0)
    H = [[G[i][k] + (mu2 if i == k else 0.0) for k in range(3)] for i in range(3)]
    adj = [[H[(k + 1) % 3][(i + 1) % 3] * H[(k + 2) % 3][(i + 2) % 3] - H[(k + 1) % 3][(i + 2) % 3] * H[(k + 2) % 3][(i + 1) % 3]
            for k in range(3)] for i in range(3)]  # adj[i][k] = cofactor of H[k][i]
    inv_det = 1.0 / (H[0][0] * adj[0][0] + H[0][1] * adj[1][0] + H[0][2] * adj[2][0])
    Hinv = [[adj[i][k] * inv_det for k in range(3)] for i in range(3)]
    Jp = [[_u.add(*(J[i][j] * Hinv[i][k] for i in range(3))) for k in range(3)] for j in range(len(J[0]))]
    return Jp, smin, mu2


class ReferenceSignals(NamedTuple):
    """The task-space reference of eq. (3) at (t, q, q̇).

    ``v = J⁺(Ẋ_d − Λe) + (I − J⁺J)ψ`` (``n``), ``a = dv/dt`` (``n``), the tip ``x``, the
    reference ``xd`` and the error ``e = x − xd`` (``d``: 2 planar, 3 spatial), the Jacobian ``J`` (``d × n``),
    σ_min(J) and the pseudo-inverse's damping μ².  Arrays from :func:`reference_signals`; lists of
    scalars (``J`` as ``[d][n]``) from :func:`reference_signals_unrolled`.
    """

    v: Float[Array, " n"]
    a: Float[Array, " n"]
    x: Float[Array, " d"]
    xd: Float[Array, " d"]
    e: Float[Array, " d"]
    J: Float[Array, "d n"]
    sigma_min: Float[Array, ""]
    pinv_damping: Float[Array, ""]


class ControlInputs(NamedTuple):
    """What :meth:`AbstractController.control` may use, as unrolled scalars (lists) for speed.

    ``t`` time; ``plant`` the simulated robot (its structure and kinematics; a controller that
    reads its parameters knows the plant exactly, as :class:`ExactController` does on purpose);
    ``q``, ``qd`` (``n`` scalars each); ``kinematics`` the plant's chain kinematics at (q, q̇);
    ``reference`` the :class:`ReferenceSignals` of eq. (3) (lists); ``s = q̇ − v`` (``n``).
    """

    t: Float[Array, ""]
    plant: AbstractRobot
    q: list
    qd: list
    kinematics: ChainKinematics
    reference: ReferenceSignals
    s: list


def _fill(z, like):
    return jnp.zeros((), like.dtype) if _u.is_zero(z) else z  # jvp needs arrays


def reference_signals_unrolled(ctrl: "AbstractController", robot: AbstractRobot, reference: AbstractReference,
                               subtasks: tuple[AbstractSubtask, ...], t, q, qd, ck: ChainKinematics) -> ReferenceSignals:
    """:func:`reference_signals` from the chain kinematics ``ck`` at (q, q̇), as lists of scalars.

    v depends on q through the tip x(q), J(q) (and ψ(q)), whose time derivatives along q̇ are
    ẋ = J q̇ and J̇ (in ``ck``): ``a = dv/dt`` is one ``jax.jvp`` of v in (t, x, J, q) along
    (1, ẋ, J̇, q̇), so no measured q̈ and no finite difference enters.
    """
    n = robot.n_vars
    x, J, Jdot = loop_model(robot).tip(robot, ck)
    x = [_fill(z, q) for z in x]
    J = [[_fill(z, q) for z in row] for row in J]
    Jdot = [[_fill(z, q) for z in row] for row in Jdot]
    dim = len(x)  # the task space's dimension: 2 (planar) or 3 (spatial)
    qdl = _u.unstack(qd)
    xdot = [_u.dot(J[c], qdl) for c in range(dim)]
    lam = [[ctrl.lam[c, d] for d in range(dim)] for c in range(dim)]

    def v_fn(t_, x_, J_, q_):
        xd, xd_dot = reference_velocity(reference, t_)
        e = [x_[c] - xd[c] for c in range(dim)]
        Jp, smin, mu2 = damped_pinv_unrolled(J_, ctrl.pinv_threshold, ctrl.pinv_max_damping)
        if dim == 2:
            task = [-(lam[c][0] * e[0] + lam[c][1] * e[1]) for c in range(2)]
        else:
            task = [-_u.dot(lam[c], e) for c in range(dim)]
        if ctrl.feedforward:
            task = [task[c] + xd_dot[c] for c in range(dim)]
        v = [_u.dot(Jp[j], task) for j in range(n)]
        if subtasks:
            psi = _u.unstack(null_space_velocity(subtasks, robot, q_))
            Jpsi = [_u.dot(J_[c], psi) for c in range(dim)]
            v = [v[j] + psi[j] - _u.dot(Jp[j], Jpsi) for j in range(n)]  # (I − J⁺J) ψ
        return v, ([xd[c] for c in range(dim)], e, smin, mu2)

    (v, aux), (a, _) = jax.jvp(v_fn, (t, x, J, q), (jnp.ones_like(t), xdot, Jdot, qd))
    xd, e, smin, mu2 = aux
    return ReferenceSignals(v, a, x, xd, e, J, smin, mu2)


def reference_signals(
    ctrl: "AbstractController",
    robot: AbstractRobot,
    reference: AbstractReference,
    subtasks: tuple[AbstractSubtask, ...],
    t: Float[Array, ""],
    q: Float[Array, " n"],
    qd: Float[Array, " n"],
) -> ReferenceSignals:
    """v(t, q) of eq. (3) and a = dv/dt along the trajectory, as arrays."""
    ck = loop_model(robot).kinematics(robot, _u.unstack(q), _u.unstack(qd))
    rs = reference_signals_unrolled(ctrl, robot, reference, subtasks, t, q, qd, ck)
    like = q[0]
    return ReferenceSignals(*(_u.stack(f, like) for f in rs[:6]), rs.sigma_min, rs.pinv_damping)


# --- controllers -----------------------------------------------------------------------------------


class AbstractController(eqx.Module):
    """A task-space controller.

    The closed loop builds the reference velocity v of eq. (3) from ``lam`` (Λ, ``d × d`` positive
    definite, d the task's dimension: 2 planar, 3 spatial), ``feedforward`` (Ẋ_d in v, under
    which eq. 4, ė = −Λe, holds exactly; ``False`` is eq. 3 as printed) and the damped
    pseudo-inverse's ``pinv_threshold`` σ₀ and ``pinv_max_damping`` μ_max (see
    :func:`damped_pinv`), then calls :meth:`control`.

    Subclass it and implement :meth:`control`; override :meth:`initial_state` if the law has a
    state of its own (integrated with the plant), :meth:`default_solver` if another solver
    suits it better, and :meth:`sample_metrics` for per-sample sweep metrics of its own.
    """

    lam: AbstractVar[Float[Array, "d d"]]
    pinv_threshold: AbstractVar[Float[Array, ""]]
    pinv_max_damping: AbstractVar[Float[Array, ""]]
    feedforward: AbstractVar[bool]

    def initial_state(self, plant: AbstractRobot) -> PyTree | None:
        """The controller's own state at t = 0 (None: the law has none)."""
        return None

    @abc.abstractmethod
    def control(self, inputs: ControlInputs, state: PyTree | None) -> tuple[list, PyTree | None]:
        """``(p, state_rate)``: the actuator input p (``n`` scalars, or an ``(n,)`` array) entering
        the dynamics as ``A p`` (eq. 1), and d(state)/dt (None without a state)."""

    def default_solver(self, rtol: float, atol: float) -> diffrax.AbstractSolver:
        """The solver the closed loop of this controller runs on when the solver config leaves it
        open: the library's :class:`~hyriso_jax.solvers.Tsit5`."""
        return Tsit5()

    def sample_metrics(self, plant_theta: Float[Array, " beta"]) -> dict[str, Array]:
        """Extra per-sample metrics of a sweep, given the sampled plant's true Θ₂ (none here)."""
        return {}


class AbstractPassivityController(AbstractController):
    """The passivity-based law ``p = Y₂(q, q̇, v, a) Θ̂ − K_s s`` (eq. 6), with ``ks`` the
    diagonal of K_s (``n``) and ``theta0`` the nominal Θ₀ (``β``); subclasses say what Θ̂ is
    (:meth:`estimate`) and how their state evolves (:meth:`state_rate`)."""

    ks: AbstractVar[Float[Array, " n"]]
    theta0: AbstractVar[Float[Array, " beta"]]

    @abc.abstractmethod
    def estimate(self, inputs: ControlInputs, Y: list, state) -> Float[Array, " beta"]:
        """Θ̂ used in eq. (6); ``Y`` is Y₂ as ``[n][β]`` scalars."""

    def state_rate(self, inputs: ControlInputs, Y: list, state):
        """d(state)/dt (no state here)."""
        return None

    def control(self, inputs, state):
        plant, rs = inputs.plant, inputs.reference
        # the regressor uses the plant's kinematics only (its parameters enter through Θ̂)
        W = loop_model(plant).parameter_forces(plant, inputs.kinematics, inputs.q, rs.v, rs.a)
        Y = _u.barrier(regressor_unrolled(plant.structure, W))
        thl = _u.unstack(self.estimate(inputs, Y, state))
        ks = _u.unstack(self.ks)
        s = inputs.s
        p = [_u.dot(Y[j], thl) - ks[j] * s[j] for j in range(len(s))]  # eq. (6)
        return p, self.state_rate(inputs, Y, state)

    def sample_metrics(self, plant_theta):
        """``theta_error_norm`` ‖Θ₀ − Θ₂‖ (the left side of eq. 11)."""
        return {"theta_error_norm": jnp.sqrt(jnp.sum((self.theta0 - plant_theta) ** 2))}


class _Gains(NamedTuple):
    lam: Array
    ks: Array
    theta0: Array
    pinv_threshold: Array
    pinv_max_damping: Array


def _common(robot: AbstractRobot, lam, ks, theta0, pinv_threshold, pinv_max_damping) -> _Gains:
    dim = loop_model(robot).task_dim
    return _Gains(_positive_definite("lam", _as_matrix(_check_finite("lam", lam), dim, "controller.lam")),
                  _diagonal("ks", ks, robot.n_vars), _theta0(theta0, robot),
                  _nonnegative("pinv_threshold", pinv_threshold), _nonnegative("pinv_max_damping", pinv_max_damping))


class AdaptiveController(AbstractPassivityController):
    """Eq. (6) with Θ̂ a state: Θ̂(0) = Θ₀ and ``Θ̂̇ = −Γ Y₂ᵀ s`` (eq. 8).

    With ``adaptation_gains`` Â (``n``, a nominal actuator diagonal) the law is
    ``Θ̂̇ = −Γ Y₂ᵀ Â s`` instead (Â = 1 is eq. 8).  ``gamma`` is Γ (``β × β``, positive definite).
    Built with scalars broadcast: Λ = λI, K_s = kI, Γ = γI, Θ₀ = θ₀·1; the defaults are the
    paper's adaptive gains (Sec. V-A).
    """

    lam: Float[Array, "d d"]
    ks: Float[Array, " n"]
    gamma: Float[Array, "beta beta"]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    adaptation_gains: Float[Array, " n"] | None
    feedforward: bool = eqx.field(static=True)

    def __init__(self, robot: AbstractRobot, *, lam=18.0, ks=1.0, gamma=2.75, theta0=0.05, adaptation_gains=None,
                 feedforward: bool = True, pinv_threshold=0.0, pinv_max_damping=0.0):
        g = _common(robot, lam, ks, theta0, pinv_threshold, pinv_max_damping)
        self.lam, self.ks, self.theta0 = g.lam, g.ks, g.theta0
        self.pinv_threshold, self.pinv_max_damping = g.pinv_threshold, g.pinv_max_damping
        beta = robot.structure.n_theta
        self.gamma = _positive_definite("gamma", _as_matrix(_check_finite("gamma", gamma), beta, "controller.gamma"))
        self.adaptation_gains = None if adaptation_gains is None else _diagonal("adaptation_gains", adaptation_gains,
                                                                                 robot.n_vars)
        self.feedforward = bool(feedforward)

    def initial_state(self, plant):
        """Θ̂(0) = Θ₀."""
        return self.theta0

    def estimate(self, inputs, Y, state):
        return state

    def state_rate(self, inputs, Y, state):
        """``−Γ Y₂ᵀ s`` (eq. 8), or ``−Γ Y₂ᵀ Â s`` with ``adaptation_gains``.  Γ w is unrolled
        scalar arithmetic: as an array reduction XLA:CPU hands this small product to a library
        call that dominates the vectorised loop."""
        s = inputs.s
        if self.adaptation_gains is not None:
            ag = _u.unstack(self.adaptation_gains)
            s = [ag[j] * s[j] for j in range(len(s))]
        w = _u.unstack(regressor_transpose_times(Y, s, inputs.q[0]))
        return -jnp.stack([_u.dot(_u.unstack(row), w) for row in _u.unstack(self.gamma)])


def robust_term(ctrl: "RobustController", w: Float[Array, " beta"]) -> Float[Array, " beta"]:
    """u of eq. (12) with w = Y₂ᵀ s: ``−ρ w/‖w‖`` outside the boundary layer ‖w‖ > ε and
    ``−(ρ/ε) w`` inside it."""
    nw = jnp.sqrt(jnp.sum(w * w))
    safe = jnp.where(nw > ctrl.eps, nw, 1.0)
    return jnp.where(nw > ctrl.eps, -ctrl.rho * w / safe, -(ctrl.rho / ctrl.eps) * w)


class RobustController(AbstractPassivityController):
    """Eq. (6) with Θ̂ = Θ₀ + u (eq. 9), u of eq. (12) with bound ``rho`` (ρ ≥ 0) and boundary
    layer ``eps`` (ε > 0).  Defaults: the paper's robust gains (Sec. V-A, Λ = 12I)."""

    lam: Float[Array, "d d"]
    ks: Float[Array, " n"]
    rho: Float[Array, ""]
    eps: Float[Array, ""]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    feedforward: bool = eqx.field(static=True)

    def __init__(self, robot: AbstractRobot, *, lam=12.0, ks=1.0, rho=8.0, eps=0.1, theta0=0.05, feedforward: bool = True,
                 pinv_threshold=0.0, pinv_max_damping=0.0):
        g = _common(robot, lam, ks, theta0, pinv_threshold, pinv_max_damping)
        self.lam, self.ks, self.theta0 = g.lam, g.ks, g.theta0
        self.pinv_threshold, self.pinv_max_damping = g.pinv_threshold, g.pinv_max_damping
        self.rho = _nonnegative("rho", rho)
        self.eps = _positive("eps", eps)
        self.feedforward = bool(feedforward)

    def estimate(self, inputs, Y, state):
        w = regressor_transpose_times(Y, inputs.s, inputs.q[0])  # Y₂ᵀ s
        return self.theta0 + robust_term(self, w)

    def default_solver(self, rtol, atol):
        """:class:`~hyriso_jax.solvers.ESDIRK5`: inside the boundary layer the loop is stiff
        (gain ρ/ε), which explicit solvers cross only in tiny steps."""
        return ESDIRK5(rtol=rtol, atol=atol)

    def sample_metrics(self, plant_theta):
        """``theta_error_norm`` and ``bound_holds``: whether ‖Θ₀ − Θ₂‖ ≤ ρ (eq. 11)."""
        m = super().sample_metrics(plant_theta)
        m["bound_holds"] = m["theta_error_norm"] <= self.rho
        return m


class ExactController(AbstractPassivityController):
    """Eq. (6) with Θ̂ the plant's true Θ₂: a baseline that knows the plant, by design."""

    lam: Float[Array, "d d"]
    ks: Float[Array, " n"]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    feedforward: bool = eqx.field(static=True)

    def __init__(self, robot: AbstractRobot, *, lam=18.0, ks=1.0, theta0=0.05, feedforward: bool = True, pinv_threshold=0.0,
                 pinv_max_damping=0.0):
        g = _common(robot, lam, ks, theta0, pinv_threshold, pinv_max_damping)
        self.lam, self.ks, self.theta0 = g.lam, g.ks, g.theta0
        self.pinv_threshold, self.pinv_max_damping = g.pinv_threshold, g.pinv_max_damping
        self.feedforward = bool(feedforward)

    def estimate(self, inputs, Y, state):
        return theta(inputs.plant)


class NominalController(AbstractPassivityController):
    """Eq. (6) with Θ̂ = Θ₀ fixed: a baseline without adaptation or robust term."""

    lam: Float[Array, "d d"]
    ks: Float[Array, " n"]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    feedforward: bool = eqx.field(static=True)

    def __init__(self, robot: AbstractRobot, *, lam=18.0, ks=1.0, theta0=0.05, feedforward: bool = True, pinv_threshold=0.0,
                 pinv_max_damping=0.0):
        g = _common(robot, lam, ks, theta0, pinv_threshold, pinv_max_damping)
        self.lam, self.ks, self.theta0 = g.lam, g.ks, g.theta0
        self.pinv_threshold, self.pinv_max_damping = g.pinv_threshold, g.pinv_max_damping
        self.feedforward = bool(feedforward)

    def estimate(self, inputs, Y, state):
        return self.theta0

