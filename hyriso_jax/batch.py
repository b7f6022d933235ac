"""Batches of sampled plants under one or more controllers in one jit-compiled call.

``batch_metrics`` samples plant i from ``(seed, i)``, runs every controller on it and returns
per-sample metrics and status: a vmapped solve over the samples, wrapped in ``jax.shard_map``
over all local devices (an adaptive-step while-loop auto-sharded by ``jit`` is very slow, so
each device runs its own vmapped solve on its slice of the indices).  On a CPU a device streams
a slice wider than 256 through 256 solver slots (``stream.stream_solve``): a slot whose sample
has finished takes the next one, so no sample holds the others back.  Multi-host: initialise
``jax.distributed`` first; ``jax.devices()`` then spans every host and the same call shards
over all of them (see the README).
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
from .simulation import Scenario, SolveOutput, SolverConfig, _trajectory
from .stream import stream_solve
from .uncertainty import UncertaintyModel, sample_key


def _sample_metrics(sc: Scenario, ctrl: Controller, th_true, sol: SolveOutput, config: SolverConfig) -> dict:
    m = run_metrics(_trajectory(sc, config, sol), sc)
    m["theta_error_norm"] = jnp.sqrt(jnp.sum((ctrl.theta0 - th_true) ** 2))  # ‖Θ₀ − Θ₂‖
    m["bound_holds"] = m["theta_error_norm"] <= ctrl.rho  # eq. (11) with the configured ρ
    return m


def _chunk(indices, seed, nominal: Scenario, controllers: Mapping[str, Controller], model: UncertaintyModel,
           config: SolverConfig, width: int):
    """The samples ``indices`` of one device: sampled plants, one streamed solve per controller
    (``stream.stream_solve`` with ``width`` slots) and per-sample metrics."""
    scs = jax.vmap(lambda i: model.sample_scenario(sample_key(seed, i), nominal))(indices)
    p = scs.plant
    out = {"index": indices, "params": jnp.concatenate([p.lengths, p.values, p.gains], axis=-1)}
    th_true = jax.vmap(theta)(p)
    n = indices.shape[0]
    for name, ctrl in controllers.items():
        ctrl_n = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape) if eqx.is_array(a) else a, ctrl)
        sci = eqx.tree_at(lambda s: s.controller, scs, ctrl_n)
        sol = stream_solve(sci, config, width)
        out[name] = jax.vmap(lambda sc, th, so: _sample_metrics(sc, ctrl, th, so, config))(sci, th_true, sol)
    return out


def shard_over_devices(per_slice, indices: Int[Array, " B"], operands, n_devices: int):
    """``per_slice(indices, operands)`` with the indices split over the first ``n_devices``
    local devices by ``jax.shard_map`` (``operands`` replicated; ``per_slice`` returns arrays
    with a leading axis of its slice's length).  B must be a multiple of ``n_devices``."""
    if n_devices == 1:
        return per_slice(indices, operands)
    mesh = jax.make_mesh((n_devices,), ("samples",), axis_types=(jax.sharding.AxisType.Auto,),
                         devices=jax.devices()[:n_devices])
    arrays, static = eqx.partition(operands, eqx.is_array)

    def per_device(idx, arrays_):
        return per_slice(idx, eqx.combine(arrays_, static))

    f = jax.shard_map(per_device, mesh=mesh, in_specs=(P("samples"), P()), out_specs=P("samples"), check_vma=False)
    return f(indices, arrays)


def sharded_vmap(fn, indices: Int[Array, " B"], operands, n_devices: int):
    """``jax.vmap(lambda i: fn(i, operands))(indices)``, sharded over devices as
    :func:`shard_over_devices` does (each device runs its own vmapped solve).  Call it inside
    ``jit``; it is differentiable (the tuner takes gradients through it)."""
    return shard_over_devices(lambda idx, ops: jax.vmap(lambda i: fn(i, ops))(idx), indices, operands, n_devices)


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


# The number of slots of a streamed solve on a CPU device (``stream.stream_solve``): the
# vmapped closed loop's working set then stays in the caches (B = 1024 of the adaptive circle,
# 24 s, Tsit5, one device, 2026-12-15: 7.4–7.9 ms per sample in consecutive sub-batches of 256,
# 8.5 in 512, 9.7–10.7 as one vmap).  Accelerators get one slot per sample of their slice.
_CPU_WIDTH = 256


def _width(n: int) -> int:
    """The slots of a streamed solve of ``n`` samples on one device."""
    return min(n, _CPU_WIDTH) if jax.default_backend() == "cpu" else n


@eqx.filter_jit
def _batch_sharded(indices, seed, nominal, controllers, model, config, n_devices: int):
    def per_slice(idx, ops):
        seed_, nominal_, controllers_, model_ = ops
        return _chunk(idx, seed_, nominal_, controllers_, model_, config, _width(idx.shape[0]))

    return shard_over_devices(per_slice, indices, (seed, nominal, controllers, model), n_devices)


def batch_metrics(
    nominal: Scenario,
    controllers: Mapping[str, Controller],
    model: UncertaintyModel,
    seed: int,
    indices: Int[Array, " B"] | np.ndarray,
    config: SolverConfig = SolverConfig(),
    n_devices: int | None = None,
) -> dict:
    """Simulate samples ``indices`` of the sweep ``(model, seed)`` under every controller.

    Returns ``{"index": (B,), "params": (B, k) sampled parameters, name: {metric: (B, ...)}}``
    for each controller ``name``; ``status`` (0 = success) is among each controller's metrics.
    The batch is padded to a multiple of the device count and trimmed again, so a chunk of any
    size runs on any number of devices with identical per-sample results.  Changing numeric
    values (seed, indices, gains, nominal parameters) never retraces; changing B does.
    """
    n_devices = n_devices or len(jax.devices())
    check_seed(seed)
    idx_p, B = pad_indices(indices, n_devices)
    out = _batch_sharded(jnp.asarray(idx_p), jnp.asarray(seed, jnp.uint32), nominal, dict(controllers), model, config,
                         n_devices)
    return jax.tree.map(lambda x: x[:B], out) if idx_p.shape[0] != B else out
