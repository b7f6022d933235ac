"""Streamed batches: W vmapped solver slots through which a chunk's N samples flow.

A vmapped ``diffrax.diffeqsolve`` steps as long as its slowest member: on the adaptive circle
(24 s, ±20 % plants, Tsit5) a batch of 256 runs to 1.3–1.4× its mean step count, the plants that
diverge before their runaway event being the slowest.  ``stream_solve`` instead keeps W slots
busy: when a sample finishes (t₁ reached, a terminal event, ``max_steps``, a solver failure) its
status is written out and its slot takes the chunk's next sample, so a chunk of N costs about
(Σ steps)/W iterations of the vmapped step rather than (N/W) × (max steps).

Each slot takes diffrax's own steps: the solver's ``step``, the step-size controller's
``init``/``adapt_step_size``, the clipping to t₁ and the dense-output saving onto the uniform
grid of ``diffrax.diffeqsolve``'s loop (diffrax 0.7, ``_integrate.loop``), with the terminal
events of ``simulation``, so a sample's steps, step count and status are those of
``simulation.simulate`` on its own (the tests check both against each other).  Forward mode
only: the tuner differentiates through ``diffeqsolve``.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .simulation import (
    Scenario,
    SolveOutput,
    SolverConfig,
    _jump_times,
    _runaway,
    _singular,
    _solver,
    _state0,
    _step_size_controller,
    _vector_field_jit,
    status_code,
)

_R = diffrax.RESULTS
from diffrax._term import WrapTerm as _WrapTerm  # noqa: E402  (what diffeqsolve wraps every term in)


class _Slot(eqx.Module):
    """The integrator state of one slot (diffrax's loop ``State`` for SaveAt(ts) and boolean
    events)."""

    tprev: Float[Array, ""]
    tnext: Float[Array, ""]
    y: dict
    solver_state: object
    controller_state: object
    made_jump: Bool[Array, ""]
    result: object  # a diffrax.RESULTS item
    runaway: Bool[Array, ""]  # the event masks of the last step
    singular: Bool[Array, ""]
    save_index: Int[Array, ""]
    n_steps: Int[Array, ""]
    n_rejected: Int[Array, ""]
    ts: Float[Array, " T"]  # the save grid
    t1_clip_floor: Float[Array, ""]  # t₁ − 100 ulp: where tnext is rounded to t₁


def _parts(sc: Scenario, config: SolverConfig):
    """(terms, solver, step-size controller) as ``diffeqsolve`` sees them: the term wrapped
    with the time direction (which, in diffrax 0.7, also makes its PID controller start from
    dt = 0.01 instead of its initial-step heuristic) and the controller wrapped likewise."""
    solver = _solver(config, sc.controller.kind)
    direction = jnp.where(jnp.zeros((), sc.t1.dtype) < sc.t1, 1, -1)
    terms = _WrapTerm(diffrax.ODETerm(_vector_field_jit), direction)
    return terms, solver, _step_size_controller(config, solver, _jump_times(sc)).wrap(direction)


def _masks(config: SolverConfig, y: dict, sc: Scenario):
    # diffrax gives the first of the events in tree order ("runaway" < "singular") priority
    runaway = _runaway(config, y)
    return runaway, _singular(config, y, sc) & ~runaway


def _init(sc: Scenario, config: SolverConfig) -> _Slot:
    """A slot at t = 0 of scenario ``sc`` (diffeqsolve's set-up: initial step, solver state,
    event values at t₀)."""
    terms, solver, controller = _parts(sc, config)
    y0 = _state0(sc)
    t1 = sc.t1
    t0 = jnp.zeros((), t1.dtype)
    dt0 = None if config.dt0 is None else jnp.asarray(config.dt0, t1.dtype)
    tnext, cstate = controller.init(terms, t0, t1, y0, dt0, sc, solver.func, solver.error_order(terms))
    tnext = jnp.minimum(tnext, t1)
    sstate = solver.init(terms, t0, tnext, y0, sc)
    runaway, singular = _masks(config, y0, sc)
    floor = t1
    for _ in range(100):
        floor = eqxi.prevbefore(floor)
    zero = jnp.zeros((), jnp.int32)
    return _Slot(t0, tnext, y0, sstate, cstate, jnp.array(False), _R.where(runaway | singular, _R.event_occurred, _R.successful),
                 runaway, singular, zero, zero, zero, jnp.linspace(t0, t1, config.n_save), floor)


def _step(s: _Slot, sc: Scenario, config: SolverConfig):
    """One step of diffeqsolve's loop body: (new slot, the step's interpolation, accepted)."""
    terms, solver, controller = _parts(sc, config)
    y, y_error, dense_info, sstate, sresult = solver.step(terms, s.tprev, s.tnext, s.y, sc, s.solver_state, s.made_jump)
    y_error = jax.tree.map(lambda x: jnp.where(jnp.isnan(x), jnp.inf, x), y_error)
    keep, tprev, tnext, made_jump, cstate, cresult = controller.adapt_step_size(
        s.tprev, s.tnext, s.y, y, sc, y_error, solver.error_order(terms), s.controller_state)
    tprev = jnp.minimum(tprev, sc.t1)
    clip = tnext > s.t1_clip_floor
    tnext = jnp.where(clip, jnp.where(keep, sc.t1, tprev + 0.5 * (sc.t1 - tprev)), tnext)
    kept = lambda a, b: jnp.where(keep, a, b)  # noqa: E731
    y = jax.tree.map(kept, y, s.y)
    sstate = jax.tree.map(kept, sstate, s.solver_state)
    made_jump = kept(made_jump, s.made_jump)
    sresult = _R.where(keep, sresult, _R.successful)
    result = _R.where(diffrax.is_okay(s.result), sresult, s.result)
    result = _R.where(diffrax.is_okay(result), cresult, result)
    runaway, singular = _masks(config, y, sc)
    result = _R.where(runaway | singular, _R.event_occurred, result)
    interp = solver.interpolation_cls(t0=s.tprev, t1=s.tnext, **dense_info)
    new = _Slot(tprev, tnext, y, sstate, cstate, made_jump, result, runaway, singular, s.save_index,
                s.n_steps + 1, s.n_rejected + jnp.where(keep, 0, 1).astype(jnp.int32), s.ts, s.t1_clip_floor)
    return new, interp, keep


def _where(pred, a, b):
    """Per-slot select between two batched pytrees (``pred``: (W,))."""
    return jax.tree.map(lambda x, y: jnp.where(pred.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b)


def stream_solve(scenarios: Scenario, config: SolverConfig, width: int, refill: int | None = None) -> SolveOutput:
    """Solve N scenarios (a batched pytree, leading axis N) with ``width`` vmapped slots.

    Returns the :class:`~hyriso_jax.simulation.SolveOutput` of every scenario (leading axis N),
    each as a single ``diffeqsolve`` would give it.  A freed slot is refilled with the next
    scenario once ``refill`` slots are free (default: a sixteenth of them; fewer once fewer
    scenarios are left), so that the set-up of new slots (a gather of their scenarios, the
    events at t₀) is shared.  Call it inside ``jit``; ``width`` and ``refill`` are static.

    Memory: the state on the save grid of all N scenarios, (N, ``n_save``, state size).
    On the adaptive circle (24 s, Tsit5, N = 1024, 2-core CPU, one process, 2026-12-17) 6.9–7.3 s
    per chunk with 256 slots (the fastest of three or five runs each; refill after 1, 16 or 64
    free slots alike) against 9.1–9.4 s for consecutive vmapped solves of 256, the same
    1 442 645 steps in all."""
    arrays, static = eqx.partition(scenarios, eqx.is_array)
    N = jax.tree.leaves(arrays)[0].shape[0]
    W = max(1, min(int(width), N))
    refill = max(1, W // 16) if refill is None else int(refill)
    take = lambda j: eqx.combine(jax.tree.map(lambda a: a[j], arrays), static)  # noqa: E731
    init = jax.vmap(lambda sc: _init(sc, config))
    step = jax.vmap(lambda s, sc: _step(s, sc, config))

    sc0 = take(jnp.arange(W))
    slots0 = init(sc0)
    y_struct = jax.eval_shape(lambda: _state0(take(0)))
    ys = jax.tree.map(lambda l: jnp.full((N, config.n_save) + l.shape, jnp.inf, l.dtype), y_struct)
    zeros = jnp.zeros((N,), jnp.int32)
    out0 = SolveOutput(ys, zeros, zeros, zeros)
    carry0 = (slots0, sc0, jnp.arange(W, dtype=jnp.int32), jnp.asarray(W, jnp.int32), out0)

    def cond(carry):
        return jnp.any(carry[2] < N)

    def body(carry):
        slots, scs, j, nxt, out = carry
        active = j < N
        old = slots
        slots, interp, keep = step(slots, scs)

        # save the grid points in (tprev, tnext] of the accepted steps (diffrax's save_ts loop);
        # the loop carries only the save indices and the buffers
        ts, n_save = slots.ts, config.n_save
        saving = active & keep

        def save_pred(idx):
            t_idx = jnp.take_along_axis(ts, jnp.minimum(idx, n_save - 1)[:, None], 1)[:, 0]
            return saving & (t_idx <= old.tnext) & (idx < n_save), t_idx

        def save_body(c):
            idx, ys_ = c
            pred, t_idx = save_pred(idx)
            vals = jax.vmap(lambda it, t: it.evaluate(t))(interp, t_idx)
            row = jnp.where(pred, j, N + jnp.arange(W))
            # distinct rows, those out of range dropped: with unique_indices XLA updates the
            # (N, T, ...) buffers in place (without it, 1.5 s more on a chunk of 256, 24 s)
            ys_ = jax.tree.map(lambda buf, v: buf.at[row, idx].set(v, mode="drop", unique_indices=True), ys_, vals)
            return idx + pred.astype(jnp.int32), ys_

        idx, ys_new = jax.lax.while_loop(lambda c: jnp.any(save_pred(c[0])[0]), save_body, (slots.save_index, out.ys))
        slots = eqx.tree_at(lambda x: x.save_index, slots, idx)

        # finished samples: write their status and step counts
        running = (slots.tprev < scs.t1) & diffrax.is_successful(slots.result)
        exhausted = running & (slots.n_steps >= config.max_steps)
        done = active & (~running | exhausted)
        result = jax.vmap(lambda e, r: _R.where(e, _R.max_steps_reached, r))(exhausted, slots.result)
        code = jax.vmap(status_code)(result, slots.singular, slots.runaway)
        row = jnp.where(done, j, N)
        out = SolveOutput(ys_new, out.status.at[row].set(code, mode="drop"),
                          out.n_steps.at[row].set(slots.n_steps, mode="drop"),
                          out.n_rejected.at[row].set(slots.n_rejected, mode="drop"))
        j = jnp.where(done, N, j)
        slots = eqx.tree_at(lambda s: s.made_jump, slots, slots.made_jump & ~done)

        # refill the free slots with the next samples, in slot order
        free = j >= N
        n_free = jnp.sum(free.astype(jnp.int32))
        left = (N - nxt).astype(jnp.int32)
        go = (left > 0) & (n_free >= jnp.minimum(refill, left))

        def load(args):
            slots_, scs_, j_, nxt_ = args
            rank = jnp.cumsum(free.astype(jnp.int32)) - 1
            new_j = jnp.where(free & (rank < left), nxt_ + rank, N)
            fill = new_j < N
            sc_new = take(jnp.minimum(new_j, N - 1))
            return (_where(fill, init(sc_new), slots_), _where(fill, sc_new, scs_), jnp.where(fill, new_j, j_),
                    (nxt_ + jnp.minimum(n_free, left)).astype(jnp.int32))

        slots, scs, j, nxt = jax.lax.cond(go, load, lambda a: a, (slots, scs, j, nxt))
        return slots, scs, j, nxt, out

    return jax.lax.while_loop(cond, body, carry0)[4]
