"""The closed loop: scenario, vector field on y = (q, q̇[, controller state]), diffrax solve, trajectory, status.

``simulate(scenario, config)`` is jit-compiled where it is defined (``eqx.filter_jit``): the
scenario is a pytree whose numeric leaves (plant parameters, gains, initial state, horizon,
reference and obstacle data) never cause a retrace; ``SolverConfig`` is static.

A compiled solve never raises: it returns a status code (``STATUS``) next to the trajectory.
Tolerances are resolved per dtype (float64 or float32, :meth:`SolverConfig.tolerances`) when the
solve is traced, and those the scenario's dtype cannot resolve are refused there.  Terminal
events stop a run whose Jacobian becomes singular (σ_min(J) < ``sigma_stop``) or whose velocity
runs away (‖q̇‖∞ > ``qd_stop`` or a non-finite state), so that one bad member of a vmapped batch
does not keep the whole batch stepping to ``max_steps``.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int, PyTree

from . import _unrolled as _u
from ._tangents import carried_tangents
from .controllers import AbstractController, ControlInputs, damped_pinv, reference_signals_unrolled
from .disturbances import AbstractDisturbance
from .dynamics import actuator_gains, solve_spd_unrolled
from .plant import loop_model
from .references import AbstractReference
from .robot import AbstractRobot
from .solvers import ESDIRK5, Adams, Rodas4
from .subtasks import AbstractSubtask, JointLimits, ObstacleAvoidance
from .xla_flags import filter_jit

STATUS = ("success", "max_steps", "singular_jacobian", "runaway", "solver_failure")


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

    plant: AbstractRobot
    controller: AbstractController
    reference: AbstractReference
    q0: Float[Array, " n"]
    qd0: Float[Array, " n"]
    t1: Float[Array, ""]
    subtasks: tuple[AbstractSubtask, ...] = ()
    disturbance: AbstractDisturbance | None = None
    obstacles: ObstacleAvoidance | None = None
    limits: JointLimits | None = None


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static configuration of the solve (changing it recompiles).

    Attributes:
        solver: any ``diffrax.AbstractSolver``, or None for the controller's own choice
            (:meth:`~hyriso_jax.controllers.AbstractController.default_solver`: Tsit5, and ESDIRK5
            for the robust law), so that one sweep runs each of its controllers on its own solver.
        stepsize_controller: any ``diffrax.AbstractStepSizeController``, or None for a PID
            controller at ``rtol``/``atol`` (see :func:`step_size_controller`).  An adaptive one
            is wrapped so that it steps onto the reference's and disturbance's breakpoints.
        rtol, atol: the tolerances of the default step-size controller and of the implicit
            solvers' Newton iterations; None: the default of the scenario's dtype
            (``DEFAULT_TOLERANCES``: 1e-6/1e-8 in float64, 1e-5/1e-5 in float32).  A value below
            what the dtype resolves (:func:`tolerance_floor`: rtol 8 ε, atol 80 ε; in float32
            9.5e-7 and 9.5e-6) is refused when the solve is traced, before any compute (see
            :meth:`tolerances`).
        max_steps: the solver's step budget (status ``max_steps`` when exhausted).
        n_save: points on the uniform save grid (≥ 2).
        dt0: the first step (None: diffrax's estimate).
        sigma_stop, qd_stop: the terminal events' thresholds on σ_min(J) and ‖q̇‖∞.
        checkpoints: only used when the solve is differentiated in reverse mode
            (``diffrax.RecursiveCheckpointAdjoint``; None: O(log max_steps) checkpoints).
    """

    solver: diffrax.AbstractSolver | None = None
    rtol: float | None = None
    atol: float | None = None
    max_steps: int = 200_000
    n_save: int = 1201
    dt0: float | None = None
    sigma_stop: float = 1e-4
    qd_stop: float = 100.0
    checkpoints: int | None = None
    stepsize_controller: diffrax.AbstractStepSizeController | None = None

    def __post_init__(self):
        if self.solver is not None and not isinstance(self.solver, diffrax.AbstractSolver):
            raise ValueError(f"solver.solver: expected a diffrax.AbstractSolver or None (the controller's default), "
                             f"got {self.solver!r}")
        if self.stepsize_controller is not None and not isinstance(self.stepsize_controller,
                                                                   diffrax.AbstractStepSizeController):
            raise ValueError("solver.stepsize_controller: expected a diffrax.AbstractStepSizeController or None "
                             f"(a PID controller at rtol/atol), got {self.stepsize_controller!r}")
        for name in ("rtol", "atol", "sigma_stop", "qd_stop"):
            v = getattr(self, name)
            optional = name in ("rtol", "atol")  # None: the dtype's default
            if v is None and optional:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not v > 0:
                raise ValueError(f"solver.{name}: expected a finite number > 0{' or None' if optional else ''}, got {v!r}")
        for name, low in (("max_steps", 1), ("n_save", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"solver.{name}: expected an integer >= {low}, got {v!r}")
        if self.n_save > MAX_SAVE_POINTS:
            raise ValueError(f"solver.n_save: at most {MAX_SAVE_POINTS:_} save points, got {self.n_save:_}")
        if self.max_steps > MAX_STEPS:
            raise ValueError(f"solver.max_steps: at most {MAX_STEPS:_} steps, got {self.max_steps:_}")
        if self.dt0 is not None and (isinstance(self.dt0, bool) or not isinstance(self.dt0, (int, float))
                                     or not math.isfinite(self.dt0) or not self.dt0 > 0):
            raise ValueError(f"solver.dt0: expected a finite number > 0 or None, got {self.dt0!r}")
        if self.checkpoints is not None and (isinstance(self.checkpoints, bool) or not isinstance(self.checkpoints, int)
                                             or not 1 <= self.checkpoints <= self.max_steps):
            raise ValueError(f"solver.checkpoints: must be in [1, max_steps = {self.max_steps}], got {self.checkpoints}")

    def tolerances(self, dtype=None) -> tuple[float, float]:
        """``(rtol, atol)`` of a closed loop computed in ``dtype`` (None: the process's default
        float dtype, :func:`default_float_dtype`): the set values, or the dtype's
        ``DEFAULT_TOLERANCES`` for those left None.

        Raises ``ValueError`` naming the field and the dtype if a set value is below
        :func:`tolerance_floor` (below it the solve gets no more accurate, and in float32 the
        robust loop runs into ``max_steps``: docs/design.md, "float32"), likewise for the tolerances of a
        ``diffrax.PIDController`` given as ``stepsize_controller``, and for a dtype other than
        float32 and float64.  Pure Python on static values: :func:`solve` calls it when it is
        traced, so a refusal comes before any compute and the check never retraces."""
        dt = check_float_dtype(dtype)
        floors = tolerance_floor(dt)
        fix = "compute in float64: jax.config.update('jax_enable_x64', True) before creating any array"
        out = []
        for k, (name, value) in enumerate((("rtol", self.rtol), ("atol", self.atol))):
            default = DEFAULT_TOLERANCES[dt.name][k]
            if value is not None and value < floors[k]:
                raise ValueError(
                    f"solver.{name} = {value:g} is below what {dt.name} resolves in the closed loop ({name} >= "
                    f"{floors[k]:.2g}, {TOLERANCE_FLOOR_EPS[k]} machine epsilons); raise solver.{name} (or leave it "
                    f"unset: {default:g} in {dt.name}), or {fix}")
            out.append(default if value is None else float(value))
        ctrl = self.stepsize_controller
        for k, name in enumerate(("rtol", "atol")):  # a PID controller of your own: its tolerances likewise
            value = getattr(ctrl, name, None) if isinstance(ctrl, diffrax.PIDController) else None
            if isinstance(value, (int, float)) and value < floors[k]:
                raise ValueError(f"solver.stepsize_controller.{name} = {value:g} is below what {dt.name} resolves in "
                                 f"the closed loop ({name} >= {floors[k]:.2g}, {TOLERANCE_FLOOR_EPS[k]} machine "
                                 f"epsilons); raise it, or {fix}")
        return out[0], out[1]


# (rtol, atol) per dtype when the config leaves them None.  float64: the paper's; float32: the
# pair at which all eight paper runs succeeded, seven of them in fewer steps than float64 at its
# defaults, with the circles' tip paths within 1e-5 m of float64 (docs/design.md, "float32").
DEFAULT_TOLERANCES = {"float64": (1e-6, 1e-8), "float32": (1e-5, 1e-5)}
# The smallest (rtol, atol) a dtype resolves, in machine epsilons (float32: 9.5e-7, 9.5e-6;
# float64: 1.8e-15, 1.8e-14).  The closed loop's error estimates and Newton corrections carry a
# rounding noise that is absolute, of order ε times the state's size (O(1) in SI units and
# radians) times the stiff loop's gains, so atol bounds what is resolved: in float32 at atol =
# 8 ε two of the paper's robust runs ran into max_steps, at 80 ε none did.  The float64 values
# are the same multiples (not measured at that limit).
TOLERANCE_FLOOR_EPS = (8, 80)


def default_float_dtype() -> jnp.dtype:
    """The dtype of the arrays the library builds from Python numbers: float64 under
    ``jax_enable_x64``, float32 otherwise (JAX's default; the library never changes it)."""
    return jnp.dtype(jnp.result_type(float))


def check_float_dtype(dtype=None) -> jnp.dtype:
    """``dtype`` (None: :func:`default_float_dtype`) if the closed loop supports it (float32,
    float64); a ``ValueError`` naming it otherwise."""
    dt = default_float_dtype() if dtype is None else jnp.dtype(dtype)
    if dt.name not in DEFAULT_TOLERANCES:
        raise ValueError(f"the closed loop computes in float32 or float64; this scenario's arrays are {dt.name} "
                         f"(its q0; cast every leaf, e.g. Robot.astype, or build it from Python numbers)")
    return dt


def tolerance_floor(dtype=None) -> tuple[float, float]:
    """The smallest ``(rtol, atol)`` a closed loop in ``dtype`` (None: the default float dtype)
    resolves: ``TOLERANCE_FLOOR_EPS`` machine epsilons (float32: 9.5e-7, 9.5e-6; float64:
    1.8e-15, 1.8e-14)."""
    eps = float(jnp.finfo(check_float_dtype(dtype)).eps)
    return TOLERANCE_FLOOR_EPS[0] * eps, TOLERANCE_FLOOR_EPS[1] * eps


# A save grid this long holds ~1 GB of trajectory per sample in float64: larger is a typo.
MAX_SAVE_POINTS = 10_000_000
# A step budget this large would run for days per sample: larger is a typo.
MAX_STEPS = 100_000_000


class LoopTerms(NamedTuple):
    """The closed-loop quantities at one (t, y): q̈ and the controller state's rate (the vector
    field), the input p and sliding variable s (``n``), the tip x, reference xd and error e
    (``d``), σ_min(J) and the pseudo-inverse's damping μ²."""

    qdd: Array
    state_rate: PyTree | None
    p: Array
    s: Array
    x: Array
    xd: Array
    e: Array
    sigma_min: Array
    pinv_damping: Array


STATE_KEY = "xc"  # the controller's own state in y (it sorts after "q" and "qd")


def initial_state(sc: Scenario) -> dict:
    """y(0) = {q, qd[, xc]}: the plant's initial state and the controller's own (``xc``)."""
    y = {"q": sc.q0, "qd": sc.qd0}
    xc = sc.controller.initial_state(sc.plant)
    if xc is not None:
        y[STATE_KEY] = xc
    return y


def loop_terms(t, y: dict, sc: Scenario) -> LoopTerms:
    """All closed-loop quantities at (t, y): the plant on its true parameters under the
    controller's input (eq. 1 with ``A p`` and the disturbance's forces).

    Computed on unrolled scalars (``hyriso_jax._unrolled``) from one chain kinematics at
    (q, q̇), which the reference signals, the controller and the plant's dynamics share.
    """
    q, qd = y["q"], y["qd"]
    ctrl, plant = sc.controller, sc.plant
    n, like = plant.structure.n_vars, q[0]
    ql, qdl = _u.unstack(q), _u.unstack(qd)
    model = loop_model(plant)
    ck = _u.barrier(model.kinematics(plant, ql, qdl))
    rs = _u.barrier(reference_signals_unrolled(ctrl, plant, sc.reference, sc.subtasks, t, q, qd, ck))
    s = [qdl[j] - rs.v[j] for j in range(n)]
    p, rate = ctrl.control(ControlInputs(t, plant, ql, qdl, ck, rs, s), y.get(STATE_KEY))
    if isinstance(p, jax.Array):
        p = _u.unstack(p)
    gains = _u.unstack(actuator_gains(plant))
    tau = [gains[j] * p[j] for j in range(n)]
    if sc.disturbance is not None:
        f = sc.disturbance.joint_forces(t, rs.J, gains)
        tau = [tau[j] + f[j] for j in range(n)]
    M, bias = _u.barrier(model.mass_and_bias(plant, ck, ql, qdl))
    qdd = jnp.stack(solve_spd_unrolled(M, [_u.sub(tau[j], bias[j]) for j in range(n)]))
    st = lambda v: _u.stack(v, like)  # noqa: E731
    return LoopTerms(qdd, rate, st(p), st(s), st(rs.x), st(rs.xd), st(rs.e), rs.sigma_min, rs.pinv_damping)


class AbstractRunningCost(eqx.Module):
    """Running costs integrated with the closed loop as extra states ``y["cost"]`` (a dict of
    scalars), so that an objective needs no saved trajectory (the tuner's)."""

    @abc.abstractmethod
    def initial(self, sc: Scenario) -> dict[str, Array]:
        """The integrals at t = 0 (zeros, one per cost term)."""

    @abc.abstractmethod
    def rates(self, t, y: dict, terms: LoopTerms, sc: Scenario) -> dict[str, Array]:
        """The integrands at (t, y), given the closed loop's :class:`LoopTerms`."""

    def constant_terms(self, sc: Scenario) -> frozenset[str]:
        """The names of the integrals whose rate is identically zero for ``sc`` (known when
        tracing): a forward-mode solve does not carry their tangents from the start
        (:func:`solve`).  The empty set by default.  Naming an integral that does change costs
        only tracing time (JAX then finds its tangent itself); the values are the same."""
        return frozenset()


def vector_field(t, y: dict, args) -> dict:
    """dy/dt of the closed loop on ``y = {"q", "qd"}``, plus the controller's state ``"xc"`` if it
    has one and the running costs ``"cost"`` if ``args`` is ``(scenario, running_cost)`` (an
    :class:`AbstractRunningCost`); otherwise ``args`` is the scenario."""
    sc, cost = args if isinstance(args, tuple) else (args, None)
    lt = loop_terms(t, y, sc)
    dy = {"q": y["qd"], "qd": lt.qdd}
    if STATE_KEY in y:
        dy[STATE_KEY] = lt.state_rate
    if cost is not None:
        dy["cost"] = cost.rates(t, y, lt, sc)
    return dy


# A nested jit: diffrax and its adjoint trace the vector field many times (stages, error
# estimate, interpolation, the backward pass); as a jit-wrapped function its jaxpr is traced once
# per shape and reused.  XLA inlines it.
_vector_field_jit = eqx.filter_jit(vector_field)


class Trajectory(eqx.Module):
    """A closed-loop run on the uniform save grid of ``T`` points.

    Points after a terminal event are invalid: ``valid`` is False there and the arrays hold
    NaN.  ``controller_state`` is the controller's own state (Θ̂, ``T × β``, for the adaptive
    law; None for a law without state); ``pinv_damping`` the damping μ² of the pseudo-inverse;
    ``obstacle_distance`` (``T × points × obstacles``) is present when the scenario monitors
    obstacles.  ``status`` is an index into ``STATUS``.
    """

    t: Float[Array, " T"]
    q: Float[Array, "T n"]
    qd: Float[Array, "T n"]
    controller_state: PyTree | None
    x: Float[Array, "T 2"]
    xd: Float[Array, "T 2"]
    e: Float[Array, "T 2"]
    p: Float[Array, "T n"]
    s: Float[Array, "T n"]
    sigma_min: Float[Array, " T"]
    pinv_damping: Float[Array, " T"]
    obstacle_distance: Float[Array, "T p m"] | None
    valid: Array
    status: Int[Array, ""]
    t_end: Float[Array, ""]
    n_steps: Int[Array, ""]
    n_rejected: Int[Array, ""]


IMPLICIT_SOLVERS = (diffrax.AbstractImplicitSolver, ESDIRK5, Rodas4)


def resolve_solver(config: SolverConfig, controller: AbstractController, dtype=None) -> diffrax.AbstractSolver:
    """The solver a loop under ``controller`` runs on: ``config.solver``, or the controller's
    :meth:`~hyriso_jax.controllers.AbstractController.default_solver` at the config's
    tolerances in ``dtype`` (:meth:`SolverConfig.tolerances`; None: the default float dtype)
    when that is None."""
    if config.solver is not None:
        return config.solver
    return controller.default_solver(*config.tolerances(dtype))


def is_implicit(solver: diffrax.AbstractSolver) -> bool:
    """Whether a step of ``solver`` solves a linear or nonlinear system (``IMPLICIT_SOLVERS``)."""
    return isinstance(solver, IMPLICIT_SOLVERS)


def step_size_controller(config: SolverConfig, solver, jumps: Array | None, dtype=None):
    """``config.stepsize_controller``, or diffrax's PID controller at the config's tolerances in
    ``dtype`` (:meth:`SolverConfig.tolerances`; None: the default float dtype), stepping onto
    ``jumps`` if given.

    The default is an I controller (diffrax's default) for one-step methods; :class:`Adams`
    gets a PI controller and steps that at most double, since its error estimate is noisier from
    step to step and its divided differences amplify rounding on strongly graded grids (as in
    Shampine & Gordon's DE/STEP)."""
    ctrl = config.stepsize_controller
    if ctrl is None:
        coefficients = dict(pcoeff=0.3, icoeff=0.3, factormax=2.0) if isinstance(solver, Adams) else {}
        rtol, atol = config.tolerances(dtype)
        ctrl = diffrax.PIDController(rtol=rtol, atol=atol, **coefficients)
    if jumps is None or not isinstance(ctrl, diffrax.AbstractAdaptiveStepSizeController):
        return ctrl
    return diffrax.ClipStepSizeController(ctrl, jump_ts=jumps)


def jump_times(sc: Scenario, extra=()) -> Array | None:
    """The reference's and disturbance's breakpoints (and ``extra`` times) inside (0, t1)."""
    parts = [sc.reference.breakpoints(), *extra]
    if sc.disturbance is not None:
        parts.append(sc.disturbance.breakpoints())
    ts = jnp.concatenate([jnp.asarray(p, sc.t1.dtype).reshape(-1) for p in parts])
    if ts.shape[0] == 0:
        return None
    # times outside (0, t1) are moved past the end, where the controller never reaches them
    return jnp.where((ts > 0) & (ts < sc.t1), ts, sc.t1 + 1.0)


def terminal_events(config: SolverConfig) -> diffrax.Event:
    """Stop on a singular Jacobian (σ_min(J) < ``sigma_stop``) or a runaway (‖q̇‖∞ >
    ``qd_stop`` or a non-finite state), so that one bad member of a vmapped batch does not keep
    the whole batch stepping to ``max_steps``."""

    def singular(t, y, args, **kw):
        sc = args[0] if isinstance(args, tuple) else args
        J = loop_model(sc.plant).tip_jacobian(sc.plant, y["q"])
        return damped_pinv(J, 0.0, 0.0)[1] < config.sigma_stop

    def runaway(t, y, args, **kw):
        leaves = jax.tree.leaves(y)
        bad = jnp.any(jnp.stack([jnp.any(~jnp.isfinite(l)) for l in leaves]))
        return bad | (jnp.max(jnp.abs(y["qd"])) > config.qd_stop)

    return diffrax.Event({"singular": singular, "runaway": runaway})


def solve(sc: Scenario, config: SolverConfig, *, cost: AbstractRunningCost | None = None,
          solver: diffrax.AbstractSolver | None = None, saveat: diffrax.SaveAt | None = None,
          extra_jumps=(), adjoint: diffrax.AbstractAdjoint | None = None) -> diffrax.Solution:
    """``diffrax.diffeqsolve`` of the closed loop of ``sc`` from t = 0 to ``sc.t1``.

    Never raises once traced (a failed solve is a status); when traced it refuses, with a
    ``ValueError``, a dtype other than float32/float64 and tolerances the dtype does not resolve
    (:meth:`SolverConfig.tolerances`; both are static, so this costs nothing per call).

    By default the solution is saved on the uniform grid of ``config.n_save`` points, on
    :func:`resolve_solver`'s solver, with reverse-mode differentiation through
    ``diffrax.RecursiveCheckpointAdjoint``.  ``cost`` integrates a running cost along (its
    integrals in ``ys["cost"]``); ``extra_jumps`` are further times to step onto.  With
    ``adjoint=diffrax.ForwardMode()`` the initial state carries zero tangents from the start
    (but for the cost's :meth:`~AbstractRunningCost.constant_terms`), so that ``jax.jvp`` and
    ``jax.jacfwd`` transform the solver's loop in two rounds instead of three; the values are
    the same.
    """
    dtype = sc.q0.dtype
    config.tolerances(dtype)  # an unsupported dtype, or tolerances it does not resolve: refused at trace time
    y0 = initial_state(sc)
    args = sc
    if cost is not None:
        y0["cost"] = cost.initial(sc)
        args = (sc, cost)
    t0 = jnp.zeros((), dtype)
    if saveat is None:
        saveat = diffrax.SaveAt(ts=jnp.linspace(t0, sc.t1, config.n_save))
    solver = resolve_solver(config, sc.controller, dtype) if solver is None else solver
    stepsize = step_size_controller(config, solver, jump_times(sc, extra_jumps), dtype)
    if adjoint is None:
        adjoint = diffrax.RecursiveCheckpointAdjoint(checkpoints=config.checkpoints)
    elif isinstance(adjoint, diffrax.ForwardMode):
        y0 = _carry_tangents(y0, args)
    return diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field_jit),
        solver,
        t0,
        sc.t1,
        config.dt0,
        y0,
        args=args,
        saveat=saveat,
        stepsize_controller=stepsize,
        max_steps=config.max_steps,
        throw=False,
        event=terminal_events(config),
        adjoint=adjoint,
    )


def _carry_tangents(y0: dict, args) -> dict:
    """``y0`` with its tangents carried as zeros from the start (:func:`carried_tangents`,
    anchored to the floating-point leaves of ``args``: the scenario and the running cost), but
    for the running costs' integrals that stay constant, whose tangents no gain ever reaches."""
    sc, cost = args if isinstance(args, tuple) else (args, None)
    fixed = frozenset() if cost is None else cost.constant_terms(sc)
    kept = {k: v for k, v in y0.get("cost", {}).items() if k in fixed}
    carried = {k: ({n: v for n, v in c.items() if n not in fixed} if k == "cost" else c) for k, c in y0.items()}
    out = carried_tangents(carried, jax.tree.leaves(eqx.filter(args, eqx.is_inexact_array)))
    if kept:
        out["cost"] = {**out["cost"], **kept}
    return out


def solution_status(sol: diffrax.Solution) -> Array:
    """The status code (``STATUS``) of a solve: success, max_steps, a terminal event, or another
    solver failure."""
    R = diffrax.RESULTS
    ev = sol.event_mask
    code = jnp.where(sol.result == R.successful, 0, jnp.where(sol.result == R.max_steps_reached, 1, 4))
    if ev is not None:
        code = jnp.where(ev["singular"], 2, code)
        code = jnp.where(ev["runaway"], 3, code)
    return code.astype(jnp.int32)


def trajectory(sc: Scenario, config: SolverConfig, sol: diffrax.Solution) -> Trajectory:
    """The :class:`Trajectory` of a solve on the uniform save grid (the closed-loop quantities
    recomputed at the saved states)."""
    y0 = initial_state(sc)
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
    xc = ys.get(STATE_KEY)
    return Trajectory(
        t=t,
        q=nan(ys["q"]),
        qd=nan(ys["qd"]),
        controller_state=None if xc is None else jax.tree.map(nan, xc),
        x=nan(lt.x),
        xd=nan(lt.xd),
        e=nan(lt.e),
        p=nan(lt.p),
        s=nan(lt.s),
        sigma_min=nan(lt.sigma_min),
        pinv_damping=nan(lt.pinv_damping),
        obstacle_distance=dist,
        valid=valid,
        status=solution_status(sol),
        t_end=t_end,
        n_steps=stats["num_steps"],
        n_rejected=stats["num_rejected_steps"],
    )


@filter_jit
def simulate(scenario: Scenario, config: SolverConfig = SolverConfig()) -> Trajectory:
    """Integrate the closed loop of ``scenario`` and return its :class:`Trajectory`.

    jit-compiled where it is defined: the scenario's numeric leaves (plant parameters, gains,
    initial state, horizon, reference and obstacle data) never cause a retrace; ``config`` and
    the scenario's structure (its classes and static fields) are static.  Never raises once
    compiled: a failed solve is a status code (``STATUS``) next to the trajectory; a dtype other
    than float32/float64, or tolerances below what the scenario's dtype resolves, are refused
    when it is traced (:meth:`SolverConfig.tolerances`), before any compute.
    """
    return trajectory(scenario, config, solve(scenario, config))
