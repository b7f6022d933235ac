"""The closed loop: scenario, vector field on (q, q̇[, Θ̂]), diffrax solve, trajectory, status.

``simulate(scenario, config)`` is jit-compiled where it is defined (``eqx.filter_jit``): the
scenario is a pytree whose numeric leaves (plant parameters, gains, initial state, horizon,
reference and obstacle data) never cause a retrace; ``SolverConfig`` is static.

A solve never raises: it returns a status code (``STATUS``) next to the trajectory.  Terminal
events stop a run whose Jacobian becomes singular (σ_min(J) < ``sigma_stop``) or whose velocity
runs away (‖q̇‖∞ > ``qd_stop`` or a non-finite state), so that one bad member of a vmapped batch
does not keep the whole batch stepping to ``max_steps``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from . import _unrolled as _u
from .controllers import (
    Controller,
    adaptation_input,
    adaptation_rate,
    damped_pinv,
    reference_signals_unrolled,
    theta_estimate,
)
from .disturbances import TipForce
from .dynamics import actuator_gains, bias_unrolled, mass_matrix_unrolled, parameter_forces_unrolled, solve_spd_unrolled
from .kinematics import chain_kinematics, tip_jacobian
from .references import Reference
from .parameters import regressor_transpose_times, regressor_unrolled, theta
from .robot import Robot
from .subtasks import JointLimits, ObstacleAvoidance, Subtask
from .xla_flags import filter_jit

STATUS = ("success", "max_steps", "singular_jacobian", "runaway", "solver_failure")
SOLVERS = ("auto", "tsit5", "adams", "diffrax_tsit5", "dopri5", "dopri8", "bosh3", "rodas4", "esdirk5", "kvaerno5", "kvaerno3")
IMPLICIT_SOLVERS = ("rodas4", "esdirk5", "kvaerno5", "kvaerno3")  # a linear solve (and Newton iterations) per step


class Scenario(eqx.Module):
    """Everything one closed-loop run needs (a pytree; batch it with a leading axis).

    Attributes:
        plant: the true robot.
        controller: gains and nominal knowledge.
        reference: X_d(t).
        q0, qd0: initial state; t1: horizon [s] (the run starts at t = 0).
        subtasks: the null-space subtasks the controller uses (empty: ψ = 0).
        disturbance: an optional tip force on the plant.
        obstacles: obstacle geometry and robot points monitored for the metrics (whether or not
            the avoidance subtask is among ``subtasks``).
        limits: joint limits monitored for the metrics (likewise).
    """

    plant: Robot
    controller: Controller
    reference: Reference
    q0: Float[Array, " n"]
    qd0: Float[Array, " n"]
    t1: Float[Array, ""]
    subtasks: tuple[Subtask, ...] = ()
    disturbance: TipForce | None = None
    obstacles: ObstacleAvoidance | None = None
    limits: JointLimits | None = None


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static configuration of the solve (changing it recompiles).

    ``solver`` one of ``SOLVERS`` (``"auto"``: per controller kind, see :func:`solver_for`, so
    that one sweep runs each of its controllers on its own solver); ``n_save`` points on the
    uniform save grid; ``checkpoints`` only matters when the solve is differentiated
    (``diffrax.RecursiveCheckpointAdjoint``: None = O(log max_steps) checkpoints and
    recomputation; more checkpoints = less recomputation and more memory, see
    ``hyriso_jax.tune``).  ``sigma_stop`` and ``qd_stop`` are the terminal events' thresholds
    (σ_min(J) and ‖q̇‖∞ [rad/s or 1/s]).

    ``qd_stop = 100``: on the adaptive circle with ±20 % plants the successful runs peak at
    15 rad/s (256 samples; the robust ones at 3.3), while a run that diverges near the singular
    configuration passes 100 rad/s about 1e-4 s before 1 000 and spent 40–50 % of its steps in
    between (Tsit5 900 of 1 990), which a vmapped batch waits for: at B = 1024 the batch's
    maximum fell from 2 404 to 1 933 Tsit5 steps, with the same statuses (the default was 1 000
    until 2026-12-15; the committed reproduction study keeps that value).
    """

    solver: str = "auto"
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: int = 200_000
    n_save: int = 1201
    dt0: float | None = None
    sigma_stop: float = 1e-4
    qd_stop: float = 100.0
    checkpoints: int | None = None

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ValueError(f"solver: unknown {self.solver!r}; allowed: {list(SOLVERS)}")
        for name in ("rtol", "atol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"solver.{name}: must be > 0, got {getattr(self, name)}")
        if self.max_steps < 1 or self.n_save < 2:
            raise ValueError("solver.max_steps must be >= 1 and solver.n_save >= 2")
        if self.checkpoints is not None and not 1 <= self.checkpoints <= self.max_steps:
            raise ValueError(f"solver.checkpoints: must be in [1, max_steps = {self.max_steps}], got {self.checkpoints}")


class LoopTerms(NamedTuple):
    qdd: Array
    theta_hat_dot: Array | None
    p: Array
    s: Array
    x: Array
    xd: Array
    e: Array
    sigma_min: Array
    damping: Array


def _state0(sc: Scenario) -> dict:
    y = {"q": sc.q0, "qd": sc.qd0}
    if sc.controller.kind == "adaptive":
        y["theta_hat"] = sc.controller.theta0
    return y


def loop_terms(t, y: dict, sc: Scenario) -> LoopTerms:
    """All closed-loop quantities at (t, y): the plant on its true parameters, eq. (6) on Θ̂.

    Computed on unrolled scalars (``hyriso_jax._unrolled``) from one :func:`chain_kinematics`
    at (q, q̇), which the reference signals, the regressor and the plant's dynamics share.
    """
    q, qd = y["q"], y["qd"]
    ctrl, plant = sc.controller, sc.plant
    s_ = plant.structure
    n, like = s_.n_vars, q[0]
    ql, qdl = _u.unstack(q), _u.unstack(qd)
    ck = _u.barrier(chain_kinematics(plant, ql, qdl))
    rs = _u.barrier(reference_signals_unrolled(ctrl, plant, sc.reference, sc.subtasks, t, q, qd, ck))
    s = [qdl[j] - rs.v[j] for j in range(n)]
    # the regressor uses the plant's kinematics only (its parameters enter through Θ̂)
    Y = _u.barrier(regressor_unrolled(s_, parameter_forces_unrolled(plant, ck, ql, rs.v, rs.a)))
    w = regressor_transpose_times(Y, s, like) if ctrl.kind == "robust" else None  # Y₂ᵀ s
    th = theta_estimate(ctrl, theta(plant), y.get("theta_hat"), w)
    thl = _u.unstack(th)
    ks = _u.unstack(ctrl.ks)
    p = [_u.dot(Y[j], thl) - ks[j] * s[j] for j in range(n)]  # eq. (6)
    gains = _u.unstack(actuator_gains(plant))
    tau = [gains[j] * p[j] for j in range(n)]
    if sc.disturbance is not None:
        F = sc.disturbance(t)
        JtF = [rs.J[0][j] * F[0] + rs.J[1][j] * F[1] for j in range(n)]
        tau = [tau[j] + (JtF[j] if sc.disturbance.entry == "physical" else gains[j] * JtF[j]) for j in range(n)]
    M, bias = _u.barrier((mass_matrix_unrolled(plant, ck), bias_unrolled(plant, ck, ql, qdl)))
    qdd = jnp.stack(solve_spd_unrolled(M, [_u.sub(tau[j], bias[j]) for j in range(n)]))
    thd = None
    if ctrl.kind == "adaptive":
        thd = adaptation_rate(ctrl, regressor_transpose_times(Y, _u.unstack(adaptation_input(ctrl, jnp.stack(s))), like))
    st = lambda v: _u.stack(v, like)  # noqa: E731
    return LoopTerms(qdd, thd, st(p), st(s), st(rs.x), st(rs.xd), st(rs.e), rs.sigma_min, rs.damping)


def vector_field(t, y: dict, sc: Scenario) -> dict:
    """dy/dt of the closed loop on y = {q, qd[, theta_hat]}."""
    lt = loop_terms(t, y, sc)
    dy = {"q": y["qd"], "qd": lt.qdd}
    if "theta_hat" in y:
        dy["theta_hat"] = lt.theta_hat_dot
    return dy


# A nested jit: diffrax and its adjoint trace the vector field many times (stages, error
# estimate, interpolation, the backward pass); as a jit-wrapped function its jaxpr is traced once
# per shape and reused, which halves the tracing time of a differentiated solve.  XLA inlines it.
_vector_field_jit = eqx.filter_jit(vector_field)


class Trajectory(eqx.Module):
    """A closed-loop run on the uniform save grid (points after a terminal event are invalid:
    ``valid`` is False there and the arrays hold NaN)."""

    t: Float[Array, " T"]
    q: Float[Array, "T n"]
    qd: Float[Array, "T n"]
    theta_hat: Float[Array, "T beta"] | None
    x: Float[Array, "T 2"]
    xd: Float[Array, "T 2"]
    e: Float[Array, "T 2"]
    p: Float[Array, "T n"]
    s: Float[Array, "T n"]
    sigma_min: Float[Array, " T"]
    damping: Float[Array, " T"]
    obstacle_distance: Float[Array, "T p m"] | None
    valid: Array
    status: Int[Array, ""]
    t_end: Float[Array, ""]
    n_steps: Int[Array, ""]
    n_rejected: Int[Array, ""]


def solver_for(name: str, kind: str) -> str:
    """The solver ``name`` stands for under a controller of ``kind``: ``"auto"`` is ESDIRK5 for
    the stiff robust loop (boundary layer ρ/ε) and Tsit5 for every other loop.

    ``"adams"`` is about twice as fast as Tsit5 on wide batches of the adaptive loop but not the
    default: its step sequence is sensitive to rounding (a 1e-15 relative change of q(0) moved
    the adaptive circle's step count by up to 1 % and Θ̂(24 s) by 1e-8 … 4e-7 relative, against
    1e-14 and the same steps under Tsit5), so a sample's results in batches of other widths, on
    other device counts or alone agree only to about a tenth of the tolerance."""
    if name != "auto":
        return name
    return "esdirk5" if kind == "robust" else "tsit5"


def _solver(config: SolverConfig, kind: str, reverse_mode: bool = False):
    """The diffrax solver of ``config`` for a loop under a controller of ``kind``.

    ``reverse_mode``: the solve will be differentiated in reverse mode (the tuner).  Tsit5 is
    then diffrax's own: the backward pass through ``solvers.Tsit5``'s stage loop (a ``cond``
    inside a scan) was 1.6× slower (tuning gradient, B = 8, 4 s, one process each, 2026-12-15:
    1.64 s against 1.04 s; B = 64, 24 s, the benchmark runs of 12:57 and 11:38: 28.9 s against
    15.6 s), while its forward advantage is in wide vmapped batches.  Reverse mode through
    ``Adams`` works but has not been measured."""
    name = solver_for(config.solver, kind)
    if name == "tsit5" and reverse_mode:
        name = "diffrax_tsit5"
    if name == "tsit5":
        from .solvers import Tsit5

        return Tsit5()
    if name == "adams":
        from .solvers import Adams

        return Adams()
    if name == "rodas4":
        from .solvers import Rodas4

        return Rodas4()
    if name == "esdirk5":
        from .solvers import ESDIRK5

        return ESDIRK5(rtol=config.rtol, atol=config.atol)
    if name in ("kvaerno5", "kvaerno3"):
        import optimistix as optx

        root = optx.Newton(rtol=config.rtol, atol=config.atol)
        cls = diffrax.Kvaerno5 if name == "kvaerno5" else diffrax.Kvaerno3
        return cls(root_finder=root)
    return {"diffrax_tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8, "bosh3": diffrax.Bosh3}[name]()


def _step_size_controller(config: SolverConfig, solver, jumps: Array | None):
    """diffrax's PID controller at the config's tolerances, stepping onto ``jumps`` if given.

    An I controller (diffrax's default) for the one-step methods.  ``Adams`` gets a PI
    controller, as its error estimate is noisier from step to step (on the adaptive circle,
    24 s, rtol 1e-6, it rejected 414 of 1 944 steps under the I controller and 147 of 1 770 with
    pcoeff = icoeff = 0.3), and steps that at most double: its divided differences amplify
    rounding on strongly graded grids (after the tiny first steps, ratios of 10 left errors of
    3e-11 in steps that should integrate a cubic exactly), as in Shampine & Gordon's DE/STEP."""
    from .solvers import Adams

    coefficients = dict(pcoeff=0.3, icoeff=0.3, factormax=2.0) if isinstance(solver, Adams) else {}
    pid = diffrax.PIDController(rtol=config.rtol, atol=config.atol, **coefficients)
    return pid if jumps is None else diffrax.ClipStepSizeController(pid, jump_ts=jumps)


def _jump_times(sc: Scenario, extra=()) -> Array | None:
    parts = [sc.reference.breakpoints(), *extra]
    if sc.disturbance is not None:
        parts.append(sc.disturbance.breakpoints())
    ts = jnp.concatenate([jnp.asarray(p, sc.t1.dtype).reshape(-1) for p in parts])
    if ts.shape[0] == 0:
        return None
    # times outside (0, t1) are moved past the end, where the controller never reaches them
    return jnp.where((ts > 0) & (ts < sc.t1), ts, sc.t1 + 1.0)


def _events(config: SolverConfig):
    def singular(t, y, args, **kw):
        sc = args[0] if isinstance(args, tuple) else args  # args = scenario or (scenario, extra)
        J = tip_jacobian(sc.plant, y["q"])
        return damped_pinv(J, 0.0, 0.0)[1] < config.sigma_stop

    def runaway(t, y, args, **kw):
        leaves = jax.tree.leaves(y)
        bad = jnp.any(jnp.stack([jnp.any(~jnp.isfinite(l)) for l in leaves]))
        return bad | (jnp.max(jnp.abs(y["qd"])) > config.qd_stop)

    return diffrax.Event({"singular": singular, "runaway": runaway})


def _solve(sc: Scenario, config: SolverConfig) -> diffrax.Solution:
    y0 = _state0(sc)
    dtype = sc.q0.dtype
    t0 = jnp.zeros((), dtype)
    ts = jnp.linspace(t0, sc.t1, config.n_save)
    solver = _solver(config, sc.controller.kind)
    stepsize = _step_size_controller(config, solver, _jump_times(sc))
    events = _events(config)
    return diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field_jit),
        solver,
        t0,
        sc.t1,
        config.dt0,
        y0,
        args=sc,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=stepsize,
        max_steps=config.max_steps,
        throw=False,
        event=events,
        adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=config.checkpoints),
    )


def _status(sol: diffrax.Solution) -> Array:
    R = diffrax.RESULTS
    ev = sol.event_mask
    code = jnp.where(sol.result == R.successful, 0, jnp.where(sol.result == R.max_steps_reached, 1, 4))
    if ev is not None:
        code = jnp.where(ev["singular"], 2, code)
        code = jnp.where(ev["runaway"], 3, code)
    return code.astype(jnp.int32)


def _trajectory(sc: Scenario, config: SolverConfig, sol: diffrax.Solution) -> Trajectory:
    y0 = _state0(sc)
    t = jnp.linspace(jnp.zeros((), sc.t1.dtype), sc.t1, config.n_save)  # the grid (diffrax puts inf past an event)
    valid = jnp.all(jnp.stack([jnp.all(jnp.isfinite(l), axis=tuple(range(1, l.ndim))) for l in jax.tree.leaves(sol.ys)]), 0)
    ys = jax.tree.map(lambda l, l0: jnp.where(valid.reshape((-1,) + (1,) * (l.ndim - 1)), l, l0), sol.ys, y0)
    lt = jax.vmap(lambda ti, yi: loop_terms(ti, yi, sc))(t, ys)
    nan = lambda a: jnp.where(valid.reshape((-1,) + (1,) * (a.ndim - 1)), a, jnp.nan)  # noqa: E731
    dist = None
    if sc.obstacles is not None:
        dist = nan(jax.vmap(lambda qi: sc.obstacles.distances(sc.plant, qi))(ys["q"]))
    t_end = jnp.max(jnp.where(valid, t, t[0]))
    stats = sol.stats
    return Trajectory(
        t=t,
        q=nan(ys["q"]),
        qd=nan(ys["qd"]),
        theta_hat=nan(ys["theta_hat"]) if "theta_hat" in ys else None,
        x=nan(lt.x),
        xd=nan(lt.xd),
        e=nan(lt.e),
        p=nan(lt.p),
        s=nan(lt.s),
        sigma_min=nan(lt.sigma_min),
        damping=nan(lt.damping),
        obstacle_distance=dist,
        valid=valid,
        status=_status(sol),
        t_end=t_end,
        n_steps=stats["num_steps"],
        n_rejected=stats["num_rejected_steps"],
    )


@filter_jit
def simulate(scenario: Scenario, config: SolverConfig = SolverConfig()) -> Trajectory:
    """Integrate the closed loop of ``scenario`` and return its :class:`Trajectory`."""
    return _trajectory(scenario, config, _solve(scenario, config))
