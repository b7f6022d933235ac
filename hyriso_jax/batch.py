"""Batches of sampled plants under one or more controllers in one jit-compiled call.

``batch_metrics`` samples plant i from ``(seed, i)``, runs every controller on it and returns
per-sample metrics and status: the samples are split over the local devices with
``jax.shard_map`` (an adaptive-step while loop auto-sharded by ``jit`` runs very slowly), and
each device runs its slice in one of two layouts:

- ``"vmap"``: the samples side by side in one vmapped solve (or consecutive vmapped
  sub-batches), each solve stepping until its slowest member is done;
- ``"sequential"``: one sample after the other (``jax.lax.map`` over single solves), so that
  on a CPU each solve compiles into a loop kernel of its own.

``"auto"`` (the default) is vmap on accelerators.  On a CPU it is sequential for batches below
``_CPU_SUB_BATCH`` = 128 samples and whenever a controller runs on an implicit solver, vmap
otherwise: below that width vmap is little or no faster per sample and compiles for longer, and
on the implicit solvers a vmapped batch compiles for about twice as long (the measurements are
in the benchmark records).  The rule looks at the batch, not at the per-device slice, so that a
sweep runs in the same layout on any number of devices.  Multi-host: initialise
``jax.distributed`` first; ``jax.devices()`` then spans every host and the same call shards over
all of them.

:func:`share_programs` prepares configured runs (the paper's eight, say) to run as few compiled
programs as their structures allow: runs that differ only by a missing disturbance or missing
subtasks get those switched off instead, and then run one after the other on one program.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P
from jaxtyping import Array, Int

from ._unrolled import _PER_LEAF_MIN_BATCH
from .controllers import AbstractController
from .metrics import run_metrics
from .parameters import theta
from .programs import ProgramCache
from .runner import RunConfig
from .simulation import Scenario, SolverConfig, is_implicit, resolve_solver, solve, trajectory
from .uncertainty import UncertaintyModel, sample_key
from .xla_flags import filter_jit, outside_loop_kernels

LAYOUTS = ("auto", "vmap", "sequential")


def _one_sample(index, seed, nominal: Scenario, controllers: Mapping[str, AbstractController],
                model: UncertaintyModel, config: SolverConfig):
    sc = model.sample_scenario(sample_key(seed, index), nominal)
    th_true = theta(sc.plant)
    out = {"index": index, "params": jnp.concatenate([sc.plant.lengths, sc.plant.values, sc.plant.gains])}
    for name, ctrl in controllers.items():
        sci = eqx.tree_at(lambda s: s.controller, sc, ctrl)
        traj = trajectory(sci, config, solve(sci, config))
        m = run_metrics(traj, sci)
        m.update(ctrl.sample_metrics(th_true))  # e.g. ‖Θ₀ − Θ₂‖ and bound (11) of the robust law
        out[name] = m
    return out


def sharded_vmap(fn, indices: Int[Array, " B"], operands, n_devices: int, sub_batch: int | None = None,
                 sequential: bool = False):
    """``jax.vmap(lambda i: fn(i, operands))(indices)``, with the indices split over the first
    ``n_devices`` local devices by ``jax.shard_map`` (each device runs its own vmapped solve;
    ``operands`` are replicated).  B must be a multiple of ``n_devices``.  Call it inside ``jit``;
    it is differentiable (the tuner takes gradients through it).

    ``sub_batch``: each device runs its slice as consecutive vmapped sub-batches of this width
    (``jax.lax.map`` with ``batch_size``; it must divide the slice), each solve stopping at its
    own slowest member.  ``sequential``: each device runs its samples one at a time instead
    (``jax.lax.map`` of ``fn`` itself, no vmap; ``sub_batch`` is then ignored)."""

    def per_slice(idx, ops):
        one = lambda i: fn(i, ops)  # noqa: E731
        if sequential:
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
    mesh = _samples_mesh(n_devices)
    arrays, static = eqx.partition(operands, eqx.is_array)

    def per_device(idx, arrays_):
        return per_slice(idx, eqx.combine(arrays_, static))

    f = jax.shard_map(per_device, mesh=mesh, in_specs=(P("samples"), P()), out_specs=P("samples"), check_vma=False)
    return f(indices, arrays)


def _samples_mesh(n_devices: int) -> jax.sharding.Mesh:
    return jax.make_mesh((n_devices,), ("samples",), axis_types=(jax.sharding.AxisType.Auto,),
                         devices=jax.devices()[:n_devices])


def replicated(tree, n_devices: int):
    """``tree`` with its array-like leaves committed to the first ``n_devices`` of
    ``jax.devices()`` (the devices :func:`sharded_vmap` shards over), a copy on each: the layout
    in which a jit-compiled caller of :func:`sharded_vmap` returns its replicated results.  A call
    that takes its own earlier output (an optimiser's gains, say) then sees its inputs in one
    layout, and its compiled program is reused rather than compiled again for the new placement.
    With one device ``tree`` is returned as it is (nothing is replicated there)."""
    if n_devices == 1:
        return tree
    sharding = jax.sharding.NamedSharding(_samples_mesh(n_devices), P())
    return jax.tree.map(lambda x: jax.device_put(x, sharding) if eqx.is_array_like(x) else x, tree)


def pad_indices(indices, n_devices: int) -> tuple[np.ndarray, int]:
    """``(indices padded to a multiple of n_devices by repeating the last one, B)``."""
    idx = np.asarray(indices, dtype=np.int32).reshape(-1)
    if idx.shape[0] == 0:
        raise ValueError("indices: need at least one sample")
    pad = (-idx.shape[0]) % n_devices
    return (np.concatenate([idx, np.repeat(idx[-1:], pad)]) if pad else idx), idx.shape[0]


def check_seed(seed) -> None:
    """Refuse a seed that :func:`~hyriso_jax.uncertainty.sample_key` cannot take (a ``ValueError``)."""
    if isinstance(seed, bool) or not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed: must be an integer in [0, 2**32), got {seed}")


# On a CPU a device runs wide batches as consecutive sub-batches of at most this width, so that
# the vmapped closed loop's working set stays in the caches (per-sample results are the same to
# the last bit).  Below 128 the closed loop switches to its stacked fusion barrier
# (``_unrolled.barrier``).  Accelerators keep the whole slice in one vmap.
_CPU_SUB_BATCH = 128
# Nor are those parts narrower than the barrier's per-leaf width: a slice of 192 is not run as
# 2 × 96 on the stacked barrier (but as 6 × 32, below).
_SUB_BATCH_MIN = _PER_LEAF_MIN_BATCH
# Slices between this width and _CPU_SUB_BATCH run as sub-batches of at most this width: a
# vmapped solve up to about this width compiles into one loop kernel
# (``xla_flags.enable_cpu_loop_kernels``), a wider one does not, and on the stacked barrier it is
# the slowest of all (see the benchmark records).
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


def resolve_layout(layout: str, controllers: Mapping[str, AbstractController], config: SolverConfig,
                   batch: int) -> str:
    """``"vmap"`` or ``"sequential"``: ``layout`` itself, or what ``"auto"`` stands for with a batch of
    ``batch`` samples (see the module docstring)."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout: expected one of {list(LAYOUTS)}, got {layout!r}")
    if layout != "auto":
        return layout
    if jax.default_backend() != "cpu":
        return "vmap"
    implicit = any(is_implicit(resolve_solver(config, c)) for c in controllers.values())
    return "sequential" if implicit or batch < _CPU_SUB_BATCH else "vmap"


@filter_jit
def _batch_sharded(indices, seed, nominal, controllers, model, config, n_devices: int, layout: str = "vmap"):
    def one(i, ops):
        seed_, nominal_, controllers_, model_ = ops
        return _one_sample(i, seed_, nominal_, controllers_, model_, config)

    sequential = layout == "sequential"
    sub = None if sequential else _sub_batch(indices.shape[0] // n_devices)
    return sharded_vmap(one, indices, (seed, nominal, controllers, model), n_devices, sub, sequential=sequential)


def batch_metrics(
    nominal: Scenario,
    controllers: Mapping[str, AbstractController],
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
    ``layout``: ``"vmap"``, ``"sequential"`` or ``"auto"`` (see the module docstring).  In the
    sequential layout a sample's results do not depend on the batch width at all; against its
    single solve (``simulate``) or a vmapped batch they agree to rounding, which the robust
    loop's Newton iterations amplify to about 1e-8 relative.
    """
    args, padded, B = _batch_args(nominal, controllers, model, seed, indices, config, n_devices, layout)
    out = _batch_sharded(*args) if programs is None else programs(_batch_sharded, *args)
    return jax.tree.map(lambda x: x[:B], out) if padded != B else out


def _batch_args(nominal, controllers, model, seed, indices, config, n_devices, layout):
    """The arguments of :func:`batch_metrics`'s program, the padded batch width and B."""
    n_devices = n_devices or len(jax.devices())
    check_seed(seed)
    idx_p, B = pad_indices(indices, n_devices)
    layout = resolve_layout(layout, controllers, config, B)
    args = (jnp.asarray(idx_p), jnp.asarray(seed, jnp.uint32), nominal, dict(controllers), model, config, n_devices,
            layout)
    return args, idx_p.shape[0], B


def _compile_batch_metrics(nominal: Scenario, controllers: Mapping[str, AbstractController], model: UncertaintyModel,
                          seed: int, indices: Int[Array, " B"] | np.ndarray, config: SolverConfig = SolverConfig(),
                          n_devices: int | None = None, layout: str = "auto") -> None:
    """Compile, without running it, the program that :func:`batch_metrics` runs for these
    arguments (the values do not matter, only what its program depends on: structure, shapes,
    B), so that the call then starts at once.  It runs no compiled program (only the eager
    single-device operations that build the arguments), so it may run in a thread beside other
    work (XLA compiles without holding Python's lock)."""
    args, _, _ = _batch_args(nominal, controllers, model, seed, indices, config, n_devices, layout)
    _batch_sharded.lower(*args).compile()


def _program_key(scenario: Scenario, solver: SolverConfig) -> tuple:
    """What a run's compiled program depends on: the structure (static fields included), shapes
    and dtypes of its scenario, and its solver config."""
    leaves, treedef = jax.tree.flatten(scenario)
    # arrays by shape and dtype; other leaves (static to filter_jit) by value
    return treedef, [(x.shape, x.dtype) if eqx.is_array(x) else x for x in leaves], solver


def _same(a: tuple, b: tuple) -> bool:
    return a[0] == b[0] and a[1] == b[1] and a[2] == b[2]


def share_programs(runs: Mapping[str, RunConfig]) -> dict[str, RunConfig]:
    """The runs, each with the disturbance and subtasks that another run of its group has and it
    lacks switched off (:meth:`~hyriso_jax.disturbances.AbstractDisturbance.switched_off`,
    :meth:`~hyriso_jax.subtasks.AbstractSubtask.switched_off`: a zero force without breakpoints,
    weight 0), so that a group runs on one compiled program; a group is the runs whose scenarios
    agree in everything else (structure, shapes, solver config).  Within a group the first
    disturbance and the first longest tuple of subtasks are the ones switched off for the others;
    a run keeps its own if it has one, and keeps its lack of one if there is no switched-off copy.

    A switched-off term adds exact zeros, but the program differs from the run's own (XLA:CPU
    contracts multiplications and additions into fused multiply-adds across whatever the program
    holds), so a run's results change by rounding, which the adaptive step-size control and the
    implicit solvers' Newton iterations amplify (for the paper's runs: at most about 1e-8 of an
    array's largest value, on the robust law; the benchmark records and ``tests/test_paper_batch.py``).
    """
    names = list(runs)
    groups: list[tuple[tuple, list[str]]] = []
    for name in names:
        rc = runs[name]
        key = _program_key(dataclasses.replace(rc.scenario, disturbance=None, subtasks=()), rc.solver)
        for k, members in groups:
            if _same(k, key):
                members.append(name)
                break
        else:
            groups.append((key, [name]))
    out = {}
    for _, members in groups:
        scs = [runs[n].scenario for n in members]
        disturbance = next((sc.disturbance for sc in scs if sc.disturbance is not None), None)
        subtasks = max((sc.subtasks for sc in scs), key=len)
        off_d = None if disturbance is None else disturbance.switched_off()
        off_s = tuple(st.switched_off() for st in subtasks)
        for n, sc in zip(members, scs):
            if sc.disturbance is None and off_d is not None:
                sc = dataclasses.replace(sc, disturbance=off_d)
            if not sc.subtasks and off_s and all(st is not None for st in off_s):
                sc = dataclasses.replace(sc, subtasks=off_s)
            rc = runs[n]
            out[n] = RunConfig(rc.name, sc, rc.solver, rc.source)
    return {n: out[n] for n in names}


def program_count(runs: Mapping[str, RunConfig]) -> int:
    """The number of distinct compiled programs ``runs`` need (by structure, shapes and solver config)."""
    keys: list = []
    for rc in runs.values():
        key = _program_key(rc.scenario, rc.solver)
        if not any(_same(key, k) for k in keys):
            keys.append(key)
    return len(keys)
