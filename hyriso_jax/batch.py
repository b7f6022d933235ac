"""Batches of sampled plants under one or more controllers in one jit-compiled call.

``batch_metrics`` samples plant i from ``(seed, i)``, runs every controller on it and returns
per-sample metrics and status: ``jax.vmap`` over the samples, wrapped in ``jax.shard_map`` over
all local devices (an adaptive-step while-loop auto-sharded by ``jit`` is very slow, so each
device runs its own vmapped solve on its slice of the indices).  Multi-host: initialise
``jax.distributed`` first; ``jax.devices()`` then spans every host and the same call shards
over all of them (see the README).

Two layouts of a device's slice (``layout``): ``"vmap"``, the samples side by side in one
vmapped solve (or consecutive vmapped sub-batches), each solve stepping until its slowest member
is done; and ``"lanes"``, one sample after the other (``jax.lax.map`` over single trajectories),
each solve a loop kernel of its own on a CPU.  ``"auto"`` (the default) is vmap on accelerators;
on a CPU it is vmap for batches of at least ``_CPU_SUB_BATCH`` = 128 samples on explicit solvers
and lanes otherwise (all controllers of the batch then run in lanes): below that width vmap runs
little or no faster per sample on Tsit5 and takes longer to compile, and on the implicit solvers
(``IMPLICIT_SOLVERS``, the robust loop's ESDIRK5) vmap is up to 1.5× faster per sample but compiles
for twice as long (11–19 s against 7–9 s), so lanes favour a short start.  Circle, 24 s, one process, alternating, 2026-12-18: adaptive (Tsit5) 64 samples at
6.4–6.9 ms per sample in lanes against 5.3–6.0 ms in vmapped sub-batches of 32, compiled in
6.2–6.5 s against 9.6–10.3 s; 1024 in vmapped sub-batches of 128 at 4.4 ms; robust (ESDIRK5)
1024 samples at 20.3 ms in lanes against 18.7–19.7 ms in vmapped sub-batches of 128, 64
samples at 20–21 ms against 14–16 ms in sub-batches of 32, which took 14 s of XLA compile
against 6.4–6.9 s.  The rule looks at the batch, not at the per-device slice, so that a sweep
runs in the same layout on any number of devices.
"""

from __future__ import annotations

from typing import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P
from jaxtyping import Array, Int

from .controllers import Controller
from .metrics import run_metrics
from .parameters import theta
from .programs import ProgramCache
from .simulation import IMPLICIT_SOLVERS, Scenario, SolverConfig, _solve, _trajectory, solver_for
from ._unrolled import _PER_LEAF_MIN_BATCH
from .uncertainty import UncertaintyModel, sample_key
from .xla_flags import filter_jit, outside_loop_kernels

LAYOUTS = ("auto", "vmap", "lanes")


def _one_sample(index, seed, nominal: Scenario, controllers: Mapping[str, Controller], model: UncertaintyModel,
                config: SolverConfig):
    sc = model.sample_scenario(sample_key(seed, index), nominal)
    th_true = theta(sc.plant)
    out = {"index": index, "params": jnp.concatenate([sc.plant.lengths, sc.plant.values, sc.plant.gains])}
    for name, ctrl in controllers.items():
        sci = eqx.tree_at(lambda s: s.controller, sc, ctrl)
        traj = _trajectory(sci, config, _solve(sci, config))
        m = run_metrics(traj, sci)
        m["theta_error_norm"] = jnp.sqrt(jnp.sum((ctrl.theta0 - th_true) ** 2))  # ‖Θ₀ − Θ₂‖
        m["bound_holds"] = m["theta_error_norm"] <= ctrl.rho  # eq. (11) with the configured ρ
        out[name] = m
    return out


def sharded_vmap(fn, indices: Int[Array, " B"], operands, n_devices: int, sub_batch: int | None = None,
                 lanes: bool = False):
    """``jax.vmap(lambda i: fn(i, operands))(indices)``, with the indices split over the first
    ``n_devices`` local devices by ``jax.shard_map`` (each device runs its own vmapped solve;
    ``operands`` are replicated).  B must be a multiple of ``n_devices``.  Call it inside ``jit``;
    it is differentiable (the tuner takes gradients through it).

    ``sub_batch``: each device runs its slice as consecutive vmapped sub-batches of this width
    (``jax.lax.map`` with ``batch_size``; it must divide the slice), each solve stopping at its
    own slowest member.  ``lanes``: each device runs its samples one at a time instead
    (``jax.lax.map`` of ``fn`` itself, no vmap; ``sub_batch`` is then ignored)."""

    def per_slice(idx, ops):
        one = lambda i: fn(i, ops)  # noqa: E731
        if lanes:
            # each sample's solver loops stay loop kernels, the loop over the samples does not
            # become one (see xla_flags.outside_loop_kernels)
            return jax.lax.map(lambda i: one(outside_loop_kernels(i)), idx)
        if sub_batch is None or sub_batch >= idx.shape[0]:
            return jax.vmap(one)(idx)
        if idx.shape[0] % sub_batch:
            raise ValueError(f"sub_batch: {sub_batch} does not divide the per-device batch of {idx.shape[0]}")
        return jax.lax.map(one, idx, batch_size=sub_batch)

    if n_devices == 1:
        return per_slice(indices, operands)
    mesh = jax.make_mesh((n_devices,), ("samples",), axis_types=(jax.sharding.AxisType.Auto,),
                         devices=jax.devices()[:n_devices])
    arrays, static = eqx.partition(operands, eqx.is_array)

    def per_device(idx, arrays_):
        return per_slice(idx, eqx.combine(arrays_, static))

    f = jax.shard_map(per_device, mesh=mesh, in_specs=(P("samples"), P()), out_specs=P("samples"), check_vma=False)
    return f(indices, arrays)


def pad_indices(indices, n_devices: int) -> tuple[np.ndarray, int]:
    """``(indices padded to a multiple of n_devices by repeating the last one, B)``."""
    idx = np.asarray(indices, dtype=np.int32).reshape(-1)
    if idx.shape[0] == 0:
        raise ValueError("indices: need at least one sample")
    pad = (-idx.shape[0]) % n_devices
    return (np.concatenate([idx, np.repeat(idx[-1:], pad)]) if pad else idx), idx.shape[0]


def check_seed(seed) -> None:
    if isinstance(seed, bool) or not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed: must be an integer in [0, 2**32), got {seed}")


# On a CPU a device runs wide batches as consecutive sub-batches of at most this width: the
# vmapped closed loop's working set then stays in the caches.  B = 1024 of the adaptive circle
# (24 s, Tsit5, one device, one process, 2026-12-15): 7.4–7.9 ms per sample in sub-batches of
# 256, 8.5 in 512, 9.7–10.7 as one vmap.  With loop kernels (2026-12-18, same batch, two A/B
# runs in one process each, fastest of 2–3 calls): 6.4 ms in sub-batches of 128 against 8.2 in
# 256, and 8.1 against 9.1; the per-sample results are the same to the last bit.  Below 128 the
# closed loop switches to its stacked fusion barrier (``_unrolled.barrier``), and 64 was slower
# (14.3 ms in the second run).  Accelerators keep the whole slice in one vmap.
_CPU_SUB_BATCH = 128
# Nor are those parts narrower than the barrier's per-leaf width: a slice of 192 is not run as
# 2 × 96 on the stacked barrier (but as 6 × 32, below).
_SUB_BATCH_MIN = _PER_LEAF_MIN_BATCH
# Slices between this width and _CPU_SUB_BATCH run as sub-batches of at most this width: a
# vmapped solve up to about this width is compiled into one loop kernel
# (``xla_flags.enable_cpu_loop_kernels``), a wider one is not, and on the stacked barrier it is
# the slowest of all.  N = 64, circle, 24 s,
# one process, alternating, 3 calls each (2026-12-18, with the compile option): adaptive 4.8–6.2
# ms per sample in sub-batches of 32, 6.0–6.1 in 16, 21.6–25.2 as one vmap; robust (ESDIRK5)
# 33.6–40.7, 41.9–47.0 and 66.6–74.2.  At N = 256 sub-batches of 128 stay the faster (adaptive
# 4.4–4.7 against 5.0–5.2 ms in 32).
_LOOP_KERNEL_BATCH = 32


def _equal_parts(width: int, limit: int, minimum: int) -> int | None:
    """The width of the fewest equal parts of at most ``limit`` and at least ``minimum``, if any."""
    parts = -(-width // limit)
    sub = width // parts
    return sub if width % parts == 0 and sub >= minimum else None


def _sub_batch(width: int) -> int | None:
    """The sub-batch width for a per-device slice of ``width`` on a CPU (None: one vmap).

    A slice wider than ``_CPU_SUB_BATCH`` runs in equal parts of at most ``_CPU_SUB_BATCH`` and
    at least ``_SUB_BATCH_MIN``; failing that, and for slices between ``_LOOP_KERNEL_BATCH`` and
    ``_CPU_SUB_BATCH``, in equal parts of at most ``_LOOP_KERNEL_BATCH``.  Slices up to
    ``_LOOP_KERNEL_BATCH``, of exactly ``_CPU_SUB_BATCH`` or without such parts are one vmap."""
    if jax.default_backend() != "cpu" or width <= _LOOP_KERNEL_BATCH or width == _CPU_SUB_BATCH:
        return None
    wide = _equal_parts(width, _CPU_SUB_BATCH, _SUB_BATCH_MIN) if width > _CPU_SUB_BATCH else None
    return wide if wide is not None else _equal_parts(width, _LOOP_KERNEL_BATCH, 1)


def resolve_layout(layout: str, controllers: Mapping[str, Controller], config: SolverConfig, batch: int) -> str:
    """``"vmap"`` or ``"lanes"``: ``layout`` itself, or what ``"auto"`` stands for with a batch of
    ``batch`` samples (see the module docstring)."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout: expected one of {list(LAYOUTS)}, got {layout!r}")
    if layout != "auto":
        return layout
    if jax.default_backend() != "cpu":
        return "vmap"
    implicit = any(solver_for(config.solver, c.kind) in IMPLICIT_SOLVERS for c in controllers.values())
    return "lanes" if implicit or batch < _CPU_SUB_BATCH else "vmap"


@filter_jit
def _batch_sharded(indices, seed, nominal, controllers, model, config, n_devices: int, layout: str = "vmap"):
    def one(i, ops):
        seed_, nominal_, controllers_, model_ = ops
        return _one_sample(i, seed_, nominal_, controllers_, model_, config)

    lanes = layout == "lanes"
    sub = None if lanes else _sub_batch(indices.shape[0] // n_devices)
    return sharded_vmap(one, indices, (seed, nominal, controllers, model), n_devices, sub, lanes=lanes)


def batch_metrics(
    nominal: Scenario,
    controllers: Mapping[str, Controller],
    model: UncertaintyModel,
    seed: int,
    indices: Int[Array, " B"] | np.ndarray,
    config: SolverConfig = SolverConfig(),
    n_devices: int | None = None,
    programs: ProgramCache | None = None,
    layout: str = "auto",
) -> dict:
    """Simulate samples ``indices`` of the sweep ``(model, seed)`` under every controller.

    Returns ``{"index": (B,), "params": (B, k) sampled parameters, name: {metric: (B, ...)}}``
    for each controller ``name``; ``status`` (0 = success) is among each controller's metrics.
    The batch is padded to a multiple of the device count and trimmed again, so a chunk of any
    size runs on any number of devices with identical per-sample results.  Changing numeric
    values (seed, indices, gains, nominal parameters) never retraces; changing B does.
    With ``programs`` (a :class:`~hyriso_jax.programs.ProgramCache`), the traced program is
    kept on disk, so that a new process with the same structure skips tracing; it needs
    ``EQX_ON_ERROR=nan`` (see :mod:`hyriso_jax.programs`), else it runs traced with a warning.
    ``layout``: ``"vmap"``, ``"lanes"`` or ``"auto"`` (see the module docstring).  In lanes a
    sample's results do not depend on the batch width at all; against its single solve
    (``simulate``) or a vmapped batch they agree to rounding, which the robust loop's Newton
    iterations amplify to about 1e-8 relative (a step or two more or fewer in 1 200).
    """
    n_devices = n_devices or len(jax.devices())
    check_seed(seed)
    idx_p, B = pad_indices(indices, n_devices)
    layout = resolve_layout(layout, controllers, config, B)
    args = (jnp.asarray(idx_p), jnp.asarray(seed, jnp.uint32), nominal, dict(controllers), model, config, n_devices,
            layout)
    out = _batch_sharded(*args) if programs is None else programs(_batch_sharded, *args)
    return jax.tree.map(lambda x: x[:B], out) if idx_p.shape[0] != B else out
