"""The tuning objective: running costs integrated with the closed loop, and the batch loss and
its gradient.

The objective is the mean over a batch of sampled plants (the sweep's uncertainty model and
``(seed, i)`` sampling) of

    w_error ∫_{t ≥ transient} ‖e‖² dt + w_effort ∫ ‖p‖² dt
        + w_collision ∫ Σ max(0, r + margin − d)² dt + w_failure · [solve failed],

differentiated through ``diffrax.diffeqsolve`` with ``RecursiveCheckpointAdjoint`` (exact
gradients of the discrete solve; ``SolverConfig.checkpoints`` trades memory for
recomputation).  The loss and its gradient over the whole batch are one jit-compiled call,
vmapped over the samples and sharded over the local devices like ``batch_metrics``.
"""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .batch import check_seed, pad_indices, sharded_vmap
from .gains import GainSpec, TuneError, apply_gains, check_specs
from .simulation import AbstractRunningCost, LoopTerms, Scenario, SolverConfig, resolve_solver, solution_status, solve
from .solvers import Tsit5
from .uncertainty import UncertaintyModel, sample_key
from .xla_flags import filter_jit

LOSS_TERMS = ("error", "effort", "collision", "failed")


class Objective(eqx.Module):
    """Weights of the tuning objective (array leaves: changing them never retraces)."""

    transient: Float[Array, ""]
    w_error: Float[Array, ""]
    w_effort: Float[Array, ""]
    w_collision: Float[Array, ""]
    margin: Float[Array, ""]
    w_failure: Float[Array, ""]


def make_objective(transient=0.0, w_error=1.0, w_effort=0.0, w_collision=0.0, margin=0.0, w_failure=1.0) -> Objective:
    vals = dict(transient=transient, w_error=w_error, w_effort=w_effort, w_collision=w_collision, margin=margin,
                w_failure=w_failure)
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


def reverse_mode_solver(config: SolverConfig, sc: Scenario):
    """The solver of a differentiated solve: the loop's own, but diffrax's Tsit5 for the library's
    (the backward pass through the library Tsit5's stage loop, a ``cond`` inside a scan, is slower,
    while its forward advantage is in wide vmapped batches)."""
    solver = resolve_solver(config, sc.controller)
    return diffrax.Tsit5() if type(solver) is Tsit5 else solver


def solve_costs(sc: Scenario, obj: Objective, config: SolverConfig) -> dict[str, Array]:
    """The objective's terms of one run and their weighted ``total``.

    The running costs (:class:`TrackingCost`) are integrated with the closed loop as extra ODE
    states (to the solver's tolerance, with the transient as a step boundary), so no trajectory
    is saved and the adjoint carries only the state.  A run stopped by a terminal event counts up
    to its end and adds ``w_failure``."""
    sol = solve(sc, config, cost=TrackingCost(obj.transient, obj.margin), solver=reverse_mode_solver(config, sc),
                saveat=diffrax.SaveAt(t1=True), extra_jumps=(obj.transient,))
    cost = jax.tree.map(lambda x: x[-1], sol.ys["cost"])
    status = solution_status(sol)
    failed = (status != 0).astype(sc.q0.dtype)
    # a failed solve's partial integrals may be non-finite: its loss is then w_failure alone
    cost = {k: jnp.where(jnp.isfinite(v), v, 0.0) for k, v in cost.items()}
    total = obj.w_error * cost["error"] + obj.w_effort * cost["effort"] + obj.w_collision * cost["collision"] \
        + obj.w_failure * failed
    return {"total": total, **cost, "failed": failed, "n_steps": sol.stats["num_steps"], "status": status}


class TuningProblem(eqx.Module):
    """What the batch objective needs besides ``z`` and the sample indices."""

    nominal: Scenario
    model: UncertaintyModel
    objective: Objective
    seed: Array
    specs: tuple[GainSpec, ...] = eqx.field(static=True)
    solver: SolverConfig = eqx.field(static=True)


def make_problem(nominal: Scenario, model: UncertaintyModel, objective: Objective, specs, seed: int,
                 solver: SolverConfig) -> TuningProblem:
    specs = tuple(specs)
    check_specs(specs, nominal)
    check_seed(seed)
    return TuningProblem(nominal, model, objective, jnp.asarray(seed, jnp.uint32), specs, solver)


def sample_scenario(problem: TuningProblem, index, z) -> Scenario:
    """Sample ``index`` of the problem's plants, with the gains of ``z``."""
    sc = problem.model.sample_scenario(sample_key(problem.seed, index), problem.nominal)
    return apply_gains(sc, z, problem.specs)


def _sample_terms(index, ops):
    z, problem = ops
    sc = sample_scenario(problem, index, z)
    return solve_costs(sc, problem.objective, problem.solver)


def _batch_loss(z, problem: TuningProblem, indices, weights, n_devices: int):
    per = sharded_vmap(_sample_terms, indices, (z, problem), n_devices)
    mean = {k: jnp.sum(weights * per[k]) / jnp.sum(weights) for k in ("total",) + LOSS_TERMS}
    return mean["total"], (mean, per)


@filter_jit
def _loss_jit(z, problem, indices, weights, n_devices):
    return _batch_loss(z, problem, indices, weights, n_devices)


_value_and_grad = filter_jit(eqx.filter_value_and_grad(_batch_loss, has_aux=True))


def _prepare_indices(indices, n_devices):
    n_devices = n_devices or len(jax.devices())
    idx, B = pad_indices(indices, n_devices)
    weights = (np.arange(idx.shape[0]) < B).astype(float)
    return jnp.asarray(idx), jnp.asarray(weights), n_devices


def batch_loss(z, problem: TuningProblem, indices, n_devices: int | None = None):
    """``(loss, (mean terms, per-sample terms))`` of the gains ``z`` over samples ``indices``
    (one jit-compiled call; changing z, seeds, weights or plant values never retraces)."""
    idx, wts, nd = _prepare_indices(indices, n_devices)
    loss, (mean, per) = _loss_jit(z, problem, idx, wts.astype(problem.nominal.q0.dtype), nd)
    B = int(np.sum(np.asarray(wts)))
    return loss, (mean, jax.tree.map(lambda x: x[:B], per))


def loss_and_grad(z, problem: TuningProblem, indices, n_devices: int | None = None):
    """``((loss, (mean terms, per-sample terms)), ∂loss/∂z)`` in one jit-compiled call."""
    idx, wts, nd = _prepare_indices(indices, n_devices)
    return _value_and_grad(z, problem, idx, wts.astype(problem.nominal.q0.dtype), nd)


# --- optimiser ----------------------------------------------------------------------------------


