"""The tuning objective: running costs integrated with the closed loop, and the batch loss and
its gradient.

The objective is the mean over a batch of sampled plants (the sweep's uncertainty model and
``(seed, i)`` sampling) of

    w_error ∫_{t ≥ transient} ‖e‖² dt + w_effort ∫ ‖p‖² dt
        + w_collision ∫ Σ max(0, r + margin − d)² dt + w_failure · [solve failed],

differentiated through ``diffrax.diffeqsolve`` in one of two modes (``GRADIENT_MODES``):

- ``"forward"``: forward-mode sensitivities, one ``jax.jvp`` tangent per tuned scalar, batched as
  one vmapped tangent axis (``jax.jacfwd``) through ``diffrax.ForwardMode``.  The solve runs on
  the loop's own solver (the library's Tsit5, ESDIRK5 for the robust law, as in the sweeps) and
  needs no checkpoints.  The initial state's tangents are carried as zeros from the start
  (:func:`~hyriso_jax.simulation.solve`), so JAX transforms the solver's loop in two rounds
  instead of three; a controller state that no gain reaches, passing a point where a function
  of it has an infinite derivative (‖x‖ at x = 0), then gives a NaN gradient: tune such a
  controller in ``"reverse"`` mode.
- ``"reverse"``: reverse mode through ``diffrax.RecursiveCheckpointAdjoint``
  (``SolverConfig.checkpoints`` trades memory for recomputation), on diffrax's Tsit5 for the
  library's (:func:`reverse_mode_solver`); cheaper when many scalars are tuned.

``"auto"`` picks forward mode up to ``FORWARD_MODE_MAX_SCALARS`` tuned scalars.  Both give the
exact gradient of the discrete solve *along its accepted step sequence*: diffrax's PID controller
stops gradients through the step-size selection (``lax.stop_gradient`` on the error ratio), so
the steps are treated as fixed, in either mode.  The two modes therefore agree to rounding on
the same solver.  The loss and its gradient over the whole batch are one jit-compiled call,
sharded over the local devices like ``batch_metrics``; on a CPU the samples run one after the
other (the forward-mode gradient always, the value by the sweeps' rule, :func:`value_layout`),
elsewhere vmapped.
"""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float

from .batch import check_seed, pad_indices, replicated, resolve_layout, sharded_vmap
from .gains import GainSpec, TuneError, apply_gains, check_specs, initial_z
from .simulation import AbstractRunningCost, LoopTerms, Scenario, SolverConfig, resolve_solver, solution_status, solve
from .solvers import Tsit5
from .uncertainty import UncertaintyModel, sample_key
from .xla_flags import filter_jit

LOSS_TERMS = ("error", "effort", "collision", "boundary", "failed")
GRADIENT_MODES = ("auto", "forward", "reverse")
# "auto": forward mode up to this many tuned scalars (the crossover measured by
# `experiments/benchmark.py --sections tuning`, see the docs' design decisions), reverse above
FORWARD_MODE_MAX_SCALARS = 24


class Objective(eqx.Module):
    """Weights of the tuning objective (array leaves: changing them never retraces)."""

    transient: Float[Array, ""]
    w_error: Float[Array, ""]
    w_effort: Float[Array, ""]
    w_collision: Float[Array, ""]
    margin: Float[Array, ""]
    w_failure: Float[Array, ""]
    w_boundary: Float[Array, ""]


def make_objective(transient=0.0, w_error=1.0, w_effort=0.0, w_collision=0.0, margin=0.0, w_failure=1.0,
                   w_boundary=0.0) -> Objective:
    """The objective's weights, checked (finite, >= 0; the message names the field).

    ``w_boundary`` weighs the robust law's boundary-layer slope ρ/ε (eq. (12): inside the layer
    ‖Y₂ᵀs‖ ≤ ε the switching term is the linear feedback −(ρ/ε)Y₂ᵀs), which sets how stiff the closed
    loop is, and with it the implicit solver's step count and how fast the input varies; zero for
    a controller without ρ and ε."""
    vals = dict(transient=transient, w_error=w_error, w_effort=w_effort, w_collision=w_collision, margin=margin,
                w_failure=w_failure, w_boundary=w_boundary)
    for k, v in vals.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise TuneError(f"objective.{k}: expected a finite number >= 0, got {v!r}")
    return Objective(**{k: jnp.asarray(float(v)) for k, v in vals.items()})


class TrackingCost(AbstractRunningCost):
    """The objective's running costs as quadrature states: ∫‖e‖² dt from ``transient`` on,
    ∫‖p‖² dt, and the clearance penalty ∫ Σ max(0, r + margin − d)² dt (zero without obstacles)."""

    transient: Float[Array, ""]
    margin: Float[Array, ""]

    def initial(self, sc):
        zero = jnp.zeros((), sc.q0.dtype)
        return {"error": zero, "effort": zero, "collision": zero}

    def rates(self, t, y, terms: LoopTerms, sc):
        e2 = jnp.sum(terms.e * terms.e)
        rates = {"error": jnp.where(t >= self.transient, e2, jnp.zeros_like(e2)), "effort": jnp.sum(terms.p * terms.p)}
        if sc.obstacles is not None:
            gap = jnp.maximum(sc.obstacles.r[None, :] + self.margin - sc.obstacles.distances(sc.plant, y["q"]), 0.0)
            rates["collision"] = jnp.sum(gap * gap)
        else:
            rates["collision"] = jnp.zeros_like(e2)
        return rates

    def constant_terms(self, sc):
        return frozenset({"collision"}) if sc.obstacles is None else frozenset()


def reverse_mode_solver(config: SolverConfig, sc: Scenario):
    """The solver of a solve differentiated in reverse mode: the loop's own, but diffrax's Tsit5
    for the library's (the backward pass through the library Tsit5's stage loop, a ``cond``
    inside a scan, is slower, while its forward advantage is in wide vmapped batches)."""
    solver = resolve_solver(config, sc.controller, sc.q0.dtype)
    return diffrax.Tsit5() if type(solver) is Tsit5 else solver


def resolve_gradient(mode: str, n_scalars: int) -> str:
    """``"forward"`` or ``"reverse"``: ``mode`` itself, or for ``"auto"`` forward mode up to
    ``FORWARD_MODE_MAX_SCALARS`` tuned scalars."""
    if mode not in GRADIENT_MODES:
        raise TuneError(f"solver.gradient: unknown {mode!r}; allowed: {list(GRADIENT_MODES)}")
    if mode == "auto":
        return "forward" if n_scalars <= FORWARD_MODE_MAX_SCALARS else "reverse"
    return mode


def boundary_gain(sc: Scenario) -> Array:
    """ρ/ε of a controller with both (the robust law's boundary-layer slope, eq. (12)), else 0."""
    c = sc.controller
    if hasattr(c, "rho") and hasattr(c, "eps"):
        return jnp.max(jnp.asarray(c.rho) / jnp.asarray(c.eps))
    return jnp.zeros((), sc.q0.dtype)


def solve_costs(sc: Scenario, obj: Objective, config: SolverConfig, gradient: str = "reverse") -> dict[str, Array]:
    """The objective's terms of one run and their weighted ``total``.

    The running costs (:class:`TrackingCost`) are integrated with the closed loop as extra ODE
    states (to the solver's tolerance, with the transient as a step boundary), so no trajectory
    is saved and the adjoint carries only the state.  A run stopped by a terminal event counts up
    to its end and adds ``w_failure``.  ``gradient`` (``"forward"`` or ``"reverse"``) is the mode
    the solve will be differentiated in: it picks the solver and diffrax's adjoint (the value is
    the same up to the solver's tolerance)."""
    if gradient == "forward":
        solver, adjoint = resolve_solver(config, sc.controller, sc.q0.dtype), diffrax.ForwardMode()
    else:
        solver, adjoint = reverse_mode_solver(config, sc), None
    sol = solve(sc, config, cost=TrackingCost(obj.transient, obj.margin), solver=solver,
                saveat=diffrax.SaveAt(t1=True), extra_jumps=(obj.transient,), adjoint=adjoint)
    cost = jax.tree.map(lambda x: x[-1], sol.ys["cost"])
    status = solution_status(sol)
    failed = (status != 0).astype(sc.q0.dtype)
    # a failed solve's partial integrals may be non-finite: its loss is then w_failure alone
    cost = {k: jnp.where(jnp.isfinite(v), v, 0.0) for k, v in cost.items()}
    cost["boundary"] = boundary_gain(sc).astype(sc.q0.dtype)
    total = obj.w_error * cost["error"] + obj.w_effort * cost["effort"] + obj.w_collision * cost["collision"] \
        + obj.w_boundary * cost["boundary"] + obj.w_failure * failed
    return {"total": total, **cost, "failed": failed, "n_steps": sol.stats["num_steps"], "status": status}


class TuningProblem(eqx.Module):
    """What the batch objective needs besides ``z`` and the sample indices."""

    nominal: Scenario
    model: UncertaintyModel
    objective: Objective
    seed: Array
    specs: tuple[GainSpec, ...] = eqx.field(static=True)
    solver: SolverConfig = eqx.field(static=True)
    gradient: str = eqx.field(static=True, default="reverse")  # "forward" or "reverse" (resolved)


def make_problem(nominal: Scenario, model: UncertaintyModel, objective: Objective, specs, seed: int,
                 solver: SolverConfig, gradient: str = "auto") -> TuningProblem:
    """A checked tuning problem; ``gradient`` (``GRADIENT_MODES``) is resolved here by the number
    of tuned scalars (:func:`resolve_gradient`)."""
    specs = tuple(specs)
    check_specs(specs, nominal)
    check_seed(seed)
    n = sum(int(np.size(v)) for v in initial_z(specs, nominal).values())
    return TuningProblem(nominal, model, objective, jnp.asarray(seed, jnp.uint32), specs, solver,
                         resolve_gradient(gradient, n))


def sample_scenario(problem: TuningProblem, index, z) -> Scenario:
    """Sample ``index`` of the problem's plants, with the gains of ``z``."""
    sc = problem.model.sample_scenario(sample_key(problem.seed, index), problem.nominal)
    return apply_gains(sc, z, problem.specs)


def _sample_terms(index, ops):
    z, problem = ops
    sc = sample_scenario(problem, index, z)
    return solve_costs(sc, problem.objective, problem.solver, problem.gradient)


def _mean_terms(per, weights):
    return {k: jnp.sum(weights * per[k]) / jnp.sum(weights) for k in ("total",) + LOSS_TERMS}


def _batch_loss(z, problem: TuningProblem, indices, weights, n_devices: int, sequential: bool = False):
    per = sharded_vmap(_sample_terms, indices, (z, problem), n_devices, sequential=sequential)
    mean = _mean_terms(per, weights)
    return mean["total"], (mean, per)


def _sample_terms_and_tangents(index, ops):
    """One sample's terms and ∂total/∂z (flattened) by forward mode: the primal solve once, one
    tangent per tuned scalar on a vmapped tangent axis (``jax.jacfwd``)."""
    z, problem = ops
    flat, unravel = ravel_pytree(z)

    def total(v):
        terms = _sample_terms(index, (unravel(v), problem))
        return terms["total"], terms

    g, terms = jax.jacfwd(total, has_aux=True)(flat)
    return terms, g


def _batch_loss_and_grad_forward(z, problem: TuningProblem, indices, weights, n_devices: int):
    # On a CPU the samples run one after another (each solve's loop stays one loop kernel, and
    # the tangent axis is the vectorised one); elsewhere vmapped, as the sweeps' "auto" layout
    sequential = jax.default_backend() == "cpu"
    per, g = sharded_vmap(_sample_terms_and_tangents, indices, (z, problem), n_devices, sequential=sequential)
    mean = _mean_terms(per, weights)
    _, unravel = ravel_pytree(z)
    grad = unravel(jnp.sum(weights[:, None] * g, axis=0) / jnp.sum(weights))
    return (mean["total"], (mean, per)), grad


@filter_jit
def _loss_jit(z, problem, indices, weights, n_devices, sequential):
    return _batch_loss(z, problem, indices, weights, n_devices, sequential)


def value_layout(problem: TuningProblem, batch: int) -> str:
    """``"vmap"`` or ``"sequential"``: how :func:`batch_loss` lays out ``batch`` samples, the
    sweeps' ``"auto"`` rule (:func:`hyriso_jax.batch.resolve_layout`) for the problem's controller
    and solver: on a CPU one sample after the other below 128 samples or on an implicit solver
    (the forward-mode gradient runs one after the other on a CPU at any width)."""
    return resolve_layout("auto", {"controller": problem.nominal.controller}, problem.solver, batch)


_reverse_value_and_grad = eqx.filter_value_and_grad(_batch_loss, has_aux=True)


@filter_jit
def _value_and_grad(z, problem, indices, weights, n_devices):
    if problem.gradient == "forward":
        return _batch_loss_and_grad_forward(z, problem, indices, weights, n_devices)
    return _reverse_value_and_grad(z, problem, indices, weights, n_devices)


def _prepare_indices(indices, n_devices):
    n_devices = n_devices or len(jax.devices())
    idx, B = pad_indices(indices, n_devices)
    weights = (np.arange(idx.shape[0]) < B).astype(float)
    return jnp.asarray(idx), jnp.asarray(weights), n_devices


def batch_loss(z, problem: TuningProblem, indices, n_devices: int | None = None):
    """``(loss, (mean terms, per-sample terms))`` of the gains ``z`` over samples ``indices``
    (one jit-compiled call; changing z, seeds, weights or plant values never retraces), in the
    layout of :func:`value_layout`.  z is first placed on the call's devices
    (:func:`hyriso_jax.batch.replicated`), so gains computed from an earlier call's output reuse
    its program."""
    args, B = _loss_args(z, problem, indices, n_devices)
    loss, (mean, per) = _loss_jit(*args)
    return loss, (mean, jax.tree.map(lambda x: x[:B], per))


def _loss_args(z, problem: TuningProblem, indices, n_devices: int | None):
    """The arguments of :func:`batch_loss`'s program, and B."""
    idx, wts, nd = _prepare_indices(indices, n_devices)
    B = int(np.sum(np.asarray(wts)))
    sequential = value_layout(problem, B) == "sequential"
    return (replicated(z, nd), problem, idx, wts.astype(problem.nominal.q0.dtype), nd, sequential), B


def _compile_batch_loss(z, problem: TuningProblem, indices, n_devices: int | None = None) -> None:
    """Compile, without running it, the program that :func:`batch_loss` runs for these
    arguments (only their structure, shapes and B matter), so that the call then starts at once.
    It runs no compiled program (only the eager single-device operations that build the
    arguments), so it may run in a thread beside other work."""
    args, _ = _loss_args(z, problem, indices, n_devices)
    _loss_jit.lower(*args).compile()


def loss_and_grad(z, problem: TuningProblem, indices, n_devices: int | None = None):
    """``((loss, (mean terms, per-sample terms)), ∂loss/∂z)`` in one jit-compiled call, by the
    problem's gradient mode (``problem.gradient``; the same numbers either way up to rounding on
    the same solver).  z is placed as in :func:`batch_loss`, so an optimiser's next gains reuse
    the program of its last."""
    return _value_and_grad(*_grad_args(z, problem, indices, n_devices))


def _grad_args(z, problem: TuningProblem, indices, n_devices: int | None):
    """The arguments of :func:`loss_and_grad`'s program."""
    idx, wts, nd = _prepare_indices(indices, n_devices)
    return replicated(z, nd), problem, idx, wts.astype(problem.nominal.q0.dtype), nd


def _lower_loss_and_grad(z, problem: TuningProblem, indices, n_devices: int | None = None):
    """:func:`loss_and_grad`'s program for these arguments, traced and lowered (JAX's
    ``Lowered``); its ``.compile()`` compiles the program the call then runs."""
    return _value_and_grad.lower(*_grad_args(z, problem, indices, n_devices))


# --- optimiser ----------------------------------------------------------------------------------


