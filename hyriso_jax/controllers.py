"""Task-space passivity-based controllers (Sec. III) and the sliding variable (eq. 3).

* reference velocity ``v(t, q) = J⁺(Ẋ_d − Λe) + (I − J⁺J)ψ`` (the feed-forward Ẋ_d makes eq. 4,
  ė = −Λe, hold exactly; ``feedforward=False`` is the paper's literal eq. 3), ``s = q̇ − v``, and
  ``a = dv/dt = ∂v/∂t + ∂v/∂q q̇`` by one ``jax.jvp`` (no measured q̈, no finite differences);
* control ``p = Y₂(q, q̇, v, a) Θ̂ − K_s s`` (eq. 6) with
  - ``adaptive``: Θ̂ a state, Θ̂(0) = Θ₀, ``Θ̂̇ = −Γ Y₂ᵀ s`` (eq. 8)
    (or ``−Γ Y₂ᵀ Â s`` with a nominal actuator diagonal Â, ``adaptation_gains``),
  - ``robust``: Θ̂ = Θ₀ + u, u of eq. (12) with bound ρ and boundary layer ε (eq. 9),
  - ``exact``: Θ̂ = the plant's true Θ₂ (a baseline; uses the plant, by design),
  - ``nominal``: Θ̂ = Θ₀ fixed (a baseline).

Gains are array leaves (vmappable, differentiable); the kind is static.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _unrolled as _u
from .kinematics import ChainKinematics, chain_kinematics, point_jacobian, point_position
from .references import Reference, reference_velocity
from .robot import Robot
from .subtasks import Subtask, null_space_velocity

KINDS = ("adaptive", "robust", "exact", "nominal")


def _as_matrix(x, n: int, name: str) -> Array:
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        return jnp.asarray(x * np.eye(n))
    if x.shape == (n,):
        return jnp.asarray(np.diag(x))
    if x.shape == (n, n):
        return jnp.asarray(x)
    raise ValueError(f"{name}: expected a scalar, a ({n},) diagonal or a ({n}, {n}) matrix, got shape {x.shape}")


class Controller(eqx.Module):
    """Gains and nominal knowledge of one task-space controller.

    Attributes:
        kind: one of ``KINDS`` (static).
        lam: Λ, ``(2, 2)`` positive definite.
        ks: K_s diagonal, ``(α,)``.
        gamma: Γ, ``(β, β)`` (adaptive only).
        rho, eps: ρ and ε of eq. (12) (robust only).
        theta0: Θ₀, the nominal parameter vector ``(β,)``.
        feedforward: include Ẋ_d in v (default; False = the paper's literal eq. 3).
        pinv_threshold, pinv_max_damping: damped pseudo-inverse ``Jᵀ(JJᵀ + μ²I)⁻¹`` with
            ``μ² = μ_max² (1 − (σ_min/σ₀)²)`` while σ_min(J) < σ₀ (σ₀ = 0: the plain J⁺).
        adaptation_gains: optional nominal actuator diagonal Â ``(α,)``: the variant
            ``Θ̂̇ = −Γ Y₂ᵀ Â s`` of the adaptation law (None: eq. 8 as printed).
    """

    kind: str = eqx.field(static=True)
    lam: Float[Array, "2 2"]
    ks: Float[Array, " n"]
    gamma: Float[Array, "beta beta"]
    rho: Float[Array, ""]
    eps: Float[Array, ""]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    adaptation_gains: Float[Array, " n"] | None
    feedforward: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"controller.kind: unknown {self.kind!r}; allowed: {list(KINDS)}")


def make_controller(
    kind: str,
    robot: Robot,
    *,
    lam=18.0,
    ks=1.0,
    gamma=2.75,
    rho=8.0,
    eps=0.1,
    theta0=0.05,
    feedforward: bool = True,
    pinv_threshold=0.0,
    pinv_max_damping=0.0,
    adaptation_gains=None,
) -> Controller:
    """Build a controller for ``robot``'s structure; scalars broadcast (Λ = λI, K_s = kI,
    Γ = γI, Θ₀ = θ₀·1).  Defaults are the paper's adaptive gains and Θ₀ = 0.05·1 (Sec. V-A)."""
    if kind not in KINDS:
        raise ValueError(f"controller.kind: unknown {kind!r}; allowed: {list(KINDS)}")
    n, beta = robot.n_vars, robot.structure.n_theta
    ks = np.asarray(ks, dtype=float)
    if ks.ndim > 1 or (ks.ndim == 1 and ks.shape != (n,)):
        raise ValueError(f"controller.ks: expected a scalar or {n} numbers (K_s is diagonal), got shape {ks.shape}")
    ks = np.broadcast_to(ks, (n,))
    theta0 = np.broadcast_to(np.asarray(theta0, dtype=float), (beta,))
    checks = {"lam": np.linalg.eigvalsh(np.asarray(_as_matrix(lam, 2, "lam"))), "ks": np.asarray(ks),
              "gamma": np.linalg.eigvalsh(np.asarray(_as_matrix(gamma, beta, "gamma"))), "eps": np.asarray(eps)}
    for name, vals in checks.items():
        if np.any(np.asarray(vals) <= 0):
            raise ValueError(f"controller.{name}: must be positive (definite), got {np.asarray(vals).tolist()}")
    if float(rho) < 0:
        raise ValueError(f"controller.rho: must be >= 0, got {rho}")
    if float(pinv_threshold) < 0 or float(pinv_max_damping) < 0:
        raise ValueError("controller.pinv_threshold / pinv_max_damping: must be >= 0")
    f = lambda x: jnp.asarray(np.asarray(x, dtype=float))  # noqa: E731
    return Controller(
        kind=kind,
        lam=_as_matrix(lam, 2, "lam"),
        ks=f(ks),
        gamma=_as_matrix(gamma, beta, "gamma"),
        rho=f(rho),
        eps=f(eps),
        theta0=f(theta0),
        pinv_threshold=f(pinv_threshold),
        pinv_max_damping=f(pinv_max_damping),
        adaptation_gains=None if adaptation_gains is None else f(np.broadcast_to(adaptation_gains, (n,))),
        feedforward=feedforward,
    )


def paper_controller(kind: str, robot: Robot, **overrides) -> Controller:
    """The paper's gains (Sec. V-A): Λ = 18I (adaptive) or 12I (robust), K_s = I, Γ = 2.75,
    ρ = 8, ε = 0.1, Θ₀ = 0.05·1."""
    lam = 12.0 if kind == "robust" else 18.0
    kw = dict(lam=lam, ks=1.0, gamma=2.75, rho=8.0, eps=0.1, theta0=0.05)
    kw.update(overrides)
    return make_controller(kind, robot, **kw)


# --- sliding variable -----------------------------------------------------------------------


def damped_pinv(J: Float[Array, "2 n"], threshold, max_damping):
    """``(J⁺, σ_min(J), μ²)``: ``J⁺ = Jᵀ(JJᵀ + μ²I)⁻¹`` with the variable damping above."""
    n = J.shape[-1]
    Jp, smin, mu2 = damped_pinv_unrolled([[J[c, j] for j in range(n)] for c in range(2)], threshold, max_damping)
    return _u.stack(Jp, J[0, 0]), smin, mu2


def damped_pinv_unrolled(J: list, threshold, max_damping):
    """:func:`damped_pinv` on ``[2][n]`` scalars; J⁺ as ``[n][2]`` scalars."""
    a, b, c = _u.dot(J[0], J[0]), _u.dot(J[0], J[1]), _u.dot(J[1], J[1])  # G = J Jᵀ
    half_gap = jnp.sqrt(jnp.maximum(0.25 * (a - c) ** 2 + b * b, 1e-300))
    lam_min = jnp.maximum(0.5 * (a + c) - half_gap, 0.0)
    smin = jnp.sqrt(jnp.maximum(lam_min, 1e-300))
    safe_thr = jnp.where(threshold > 0, threshold, 1.0)
    mu2 = jnp.where(smin < threshold, max_damping**2 * (1.0 - (smin / safe_thr) ** 2), 0.0)
    a, c = a + mu2, c + mu2
    inv_det = 1.0 / (a * c - b * b)
    g00, g01, g11 = c * inv_det, -b * inv_det, a * inv_det  # (JJᵀ + μ²I)⁻¹
    Jp = [[J[0][j] * g00 + J[1][j] * g01, J[0][j] * g01 + J[1][j] * g11] for j in range(len(J[0]))]
    return Jp, smin, mu2


class ReferenceSignals(NamedTuple):
    """v, a = dv/dt, and the task-space quantities at (t, q, q̇)."""

    v: Float[Array, " n"]
    a: Float[Array, " n"]
    x: Float[Array, " 2"]
    xd: Float[Array, " 2"]
    e: Float[Array, " 2"]
    J: Float[Array, "2 n"]
    sigma_min: Float[Array, ""]
    damping: Float[Array, ""]


def reference_signals_unrolled(ctrl: Controller, robot: Robot, reference: Reference, subtasks: tuple[Subtask, ...],
                               t, q, qd, ck: ChainKinematics) -> ReferenceSignals:
    """:func:`reference_signals` from the chain kinematics ``ck`` at (q, q̇); ``v``, ``a``, ``x``,
    ``xd``, ``e`` as lists of scalars and ``J`` as ``[2][n]``.

    v depends on q through the tip x(q), J(q) (and ψ(q)), whose time derivatives along q̇ are
    ẋ = J q̇ and J̇ (in ``ck``): ``a = dv/dt`` is one ``jax.jvp`` of v in (t, x, J, q) along
    (1, ẋ, J̇, q̇), the kinematics computed once.
    """
    n = robot.n_vars
    ones = np.ones(robot.structure.n_links)
    fill = lambda z: jnp.zeros((), q.dtype) if _u.is_zero(z) else z  # noqa: E731  (jvp needs arrays)
    x = [fill(z) for z in point_position(ck, ones)]
    J = [[fill(z) for z in row] for row in point_jacobian(ck, ones)]
    Jdot = [[fill(z) for z in row] for row in point_jacobian(ck, ones, "Jdot")]
    qdl = _u.unstack(qd)
    xdot = [_u.dot(J[c], qdl) for c in range(2)]
    lam = [[ctrl.lam[c, d] for d in range(2)] for c in range(2)]

    def v_fn(t_, x_, J_, q_):
        xd, xd_dot = reference_velocity(reference, t_)
        e = [x_[c] - xd[c] for c in range(2)]
        Jp, smin, mu2 = damped_pinv_unrolled(J_, ctrl.pinv_threshold, ctrl.pinv_max_damping)
        task = [-(lam[c][0] * e[0] + lam[c][1] * e[1]) for c in range(2)]
        if ctrl.feedforward:
            task = [task[c] + xd_dot[c] for c in range(2)]
        v = [_u.dot(Jp[j], task) for j in range(n)]
        if subtasks:
            psi = _u.unstack(null_space_velocity(subtasks, robot, q_))
            Jpsi = [_u.dot(J_[c], psi) for c in range(2)]
            v = [v[j] + psi[j] - _u.dot(Jp[j], Jpsi) for j in range(n)]  # (I − J⁺J) ψ
        return v, ([xd[0], xd[1]], e, smin, mu2)

    (v, aux), (a, _) = jax.jvp(v_fn, (t, x, J, q), (jnp.ones_like(t), xdot, Jdot, qd))
    xd, e, smin, mu2 = aux
    return ReferenceSignals(v, a, x, xd, e, J, smin, mu2)


def reference_signals(
    ctrl: Controller,
    robot: Robot,
    reference: Reference,
    subtasks: tuple[Subtask, ...],
    t: Float[Array, ""],
    q: Float[Array, " n"],
    qd: Float[Array, " n"],
) -> ReferenceSignals:
    """v(t, q) and a = dv/dt along the trajectory (one ``jax.jvp`` along (1, q̇); arrays)."""
    rs = reference_signals_unrolled(ctrl, robot, reference, subtasks, t, q, qd, chain_kinematics(robot, q, qd))
    like = q[0]
    return ReferenceSignals(*(_u.stack(f, like) for f in rs[:6]), rs.sigma_min, rs.damping)


# --- control laws -----------------------------------------------------------------------------


def robust_term(ctrl: Controller, w: Float[Array, " beta"]) -> Float[Array, " beta"]:
    """u of eq. (12), with w = Y₂ᵀ s."""
    nw = jnp.sqrt(jnp.sum(w * w))
    safe = jnp.where(nw > ctrl.eps, nw, 1.0)
    return jnp.where(nw > ctrl.eps, -ctrl.rho * w / safe, -(ctrl.rho / ctrl.eps) * w)


def theta_estimate(ctrl: Controller, theta_true, theta_hat_state, w):
    """Θ̂ used in eq. (6) for each controller kind (w = Y₂ᵀ s, used by the robust law)."""
    if ctrl.kind == "adaptive":
        return theta_hat_state
    if ctrl.kind == "exact":
        return theta_true
    if ctrl.kind == "nominal":
        return ctrl.theta0
    return ctrl.theta0 + robust_term(ctrl, w)  # eq. (9)


def adaptation_input(ctrl: Controller, s):
    """What the adaptation law projects on Y₂ᵀ: s (eq. 8), or Â s with ``adaptation_gains``."""
    return s if ctrl.adaptation_gains is None else ctrl.adaptation_gains * s


def adaptation_rate(ctrl: Controller, w):
    """Θ̂̇ = −Γ w with w = Y₂ᵀ ``adaptation_input(s)``: −Γ Y₂ᵀ s (eq. 8) or −Γ Y₂ᵀ Â s.

    Γ w on unrolled scalars: as an array reduction, XLA on CPU hands this small matrix-vector
    product to a library kernel that cost 18 % of the vmapped closed-loop right-hand side."""
    wl = _u.unstack(w)
    return -jnp.stack([_u.dot(_u.unstack(row), wl) for row in _u.unstack(ctrl.gamma)])
