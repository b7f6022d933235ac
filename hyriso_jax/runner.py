"""Run one configured scenario and write its outputs (used by ``hyriso run``, ``hyriso
reproduce``, the experiments and the tests alike)."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import time
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._atomic import atomic_write_bytes, atomic_write_text, remove_stale_temporaries  # noqa: F401 (re-exported)
from .metrics import body_metrics, run_metrics, status_name
from .plant import loop_model
from .plotting import save_run_figures
from .programs import ProgramCache
from .simulation import Scenario, SolverConfig, Trajectory, resolve_solver, simulate
from .xla_flags import filter_jit


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """A validated run: ``scenario`` (the pytree ``simulate`` takes), ``solver``, a ``name`` and
    the ``source`` it came from (a file name, or any label)."""

    name: str
    scenario: Scenario
    solver: SolverConfig
    source: str = "<python>"

    def __repr__(self):
        return f"RunConfig({self.name!r} from {self.source})"


@dataclasses.dataclass
class RunResult:
    """One executed run: its ``name``, the saved :class:`~hyriso_jax.simulation.Trajectory`, its
    metrics (:func:`~hyriso_jax.metrics.run_metrics` and the whole-body clearance, as NumPy / Python
    values, with ``status_name``, ``wall_s`` and the ``solver`` that ran) and the solver config."""

    name: str
    trajectory: Trajectory
    metrics: dict[str, Any]  # NumPy / Python values
    wall_s: float  # wall time of the call (compile included the first time a structure is seen)
    solver: SolverConfig


@filter_jit
def _simulate_with_metrics(scenario: Scenario, solver: SolverConfig):
    """The trajectory's fields (a tuple in their order: a structure the program cache can store,
    and the same program as for the trajectory itself) and the run's metrics."""
    traj = simulate(scenario, solver)
    return tuple(getattr(traj, f.name) for f in dataclasses.fields(traj)), run_metrics(traj, scenario, whole_body=False)


@filter_jit
def _body_metrics(traj: Trajectory, scenario: Scenario):
    return body_metrics(traj, scenario)


def with_horizon(rc: RunConfig, horizon: float, n_save: int | None = None) -> RunConfig:
    """A copy of a run config with another horizon (and save-grid size)."""
    sc = eqx.tree_at(lambda s: s.t1, rc.scenario, jnp.asarray(float(horizon), rc.scenario.t1.dtype))
    solver = rc.solver if n_save is None else dataclasses.replace(rc.solver, n_save=int(n_save))
    return RunConfig(rc.name, sc, solver, rc.source)


def execute(rc: RunConfig, programs: ProgramCache | None = None) -> RunResult:
    """Simulate a run and compute its metrics (:func:`~hyriso_jax.metrics.run_metrics`): the solve
    and the metrics in one jit-compiled call, the whole-body clearance in a second one (see
    :func:`~hyriso_jax.metrics.body_metrics`).

    With ``programs`` (a :class:`~hyriso_jax.programs.ProgramCache`) both traced programs are
    kept on disk, so that a new process running the same structure skips tracing (the same
    program: the same numbers)."""
    t0 = time.perf_counter()
    args = (rc.scenario, rc.solver)
    fields, m = _simulate_with_metrics(*args) if programs is None else programs(_simulate_with_metrics, *args)
    traj = Trajectory(*fields)
    body = _body_metrics(traj, rc.scenario) if programs is None else programs(_body_metrics, traj, rc.scenario)
    m = {**m, **body}
    traj, m = jax.block_until_ready((traj, m))
    wall = time.perf_counter() - t0
    metrics = {k: np.asarray(v) for k, v in m.items()}
    metrics = {k: (v.item() if v.ndim == 0 else v) for k, v in metrics.items()}
    metrics["status_name"] = status_name(metrics["status"])
    metrics["wall_s"] = wall
    metrics["solver"] = solver_name(resolve_solver(rc.solver, rc.scenario.controller, rc.scenario.q0.dtype))
    return RunResult(rc.name, traj, metrics, wall, rc.solver)



def execute_each(runs: Mapping[str, RunConfig], programs: ProgramCache | None = None,
                 workers: int | None = None) -> Iterator[tuple[str, RunResult]]:
    """:func:`execute` of every run, ``workers`` of them side by side in threads (None: one per
    CPU core, at most one per run), yielding ``(name, result)`` as each finishes.

    JAX releases Python's lock while XLA compiles or runs, so a cold start compiles on every
    core (tracing, which holds the lock, goes one run at a time).  Each run runs on its own
    program, as one call of :func:`execute` would: the numbers do not depend on ``workers``.
    Raises ``ValueError`` for a ``workers`` that is not a whole number >= 1 before any run
    starts; on an error or an interrupt, the runs not yet started are dropped."""
    if workers is None:
        workers = max(1, min(len(runs), os.cpu_count() or 1))
    elif isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a whole number >= 1 or None (one per CPU core), got {workers!r}")
    return _execute_each(dict(runs), programs, workers)


def _execute_each(runs: dict[str, RunConfig], programs, workers: int) -> Iterator[tuple[str, RunResult]]:
    if not runs:
        return
    pool = ThreadPoolExecutor(max_workers=workers)
    try:
        pending = {pool.submit(execute, rc, programs): name for name, rc in runs.items()}
        for done in as_completed(pending):
            yield pending[done], done.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

def solver_name(solver) -> str:
    """A solver's name for reports: its class name in lower case (``tsit5``, ``esdirk5``), with
    ``diffrax_`` before a diffrax solver whose name the library's own solvers share."""
    name = type(solver).__name__.lower()
    own = {"tsit5", "adams", "rodas4", "esdirk5"}
    return f"diffrax_{name}" if name in own and type(solver).__module__.startswith("diffrax") else name


def _named_leaves(state) -> list[tuple[str, object]]:
    """The leaves of a controller state named ``controller_state[...]`` by their pytree path
    (a single array is ``controller_state``)."""
    flat = jax.tree_util.tree_flatten_with_path(state)[0]
    return [("controller_state" + jax.tree_util.keystr(path), leaf) for path, leaf in flat]


def to_jsonable(x):
    """NumPy/JAX values → plain JSON values (inf/NaN as strings, so the JSON stays standard)."""
    if isinstance(x, dict):
        return {k: to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, (np.ndarray, jax.Array)):
        return to_jsonable(np.asarray(x).tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if np.isfinite(x) else ("inf" if x > 0 else "-inf" if x < 0 else "nan")
    return x


@filter_jit
def _robot_shapes(robot, q):
    """The robot's shape at each row of ``q`` (one program, not an op-by-op vmap)."""
    model = loop_model(robot)
    return jax.vmap(lambda qi: model.robot_shape(robot, qi))(q)


def trajectory_arrays(result: RunResult, scenario: Scenario, n_poses: int = 8) -> dict[str, np.ndarray]:
    """The saved arrays of a run plus robot shapes at ``n_poses`` instants (for the figures)."""
    tr = result.trajectory
    out = {k: np.asarray(getattr(tr, k)) for k in ("t", "q", "qd", "x", "xd", "e", "p", "s", "sigma_min")}
    if tr.controller_state is not None:
        for k, leaf in _named_leaves(tr.controller_state):
            out[k] = np.asarray(leaf)
    return with_poses(out, scenario, np.asarray(tr.valid), n_poses)


def with_poses(arrays: dict[str, np.ndarray], scenario: Scenario, valid: np.ndarray, n_poses: int = 8) -> dict[str, np.ndarray]:
    """``arrays`` (with ``t`` and ``q``) plus ``shapes`` and ``pose_times``: the robot's shape at
    ``n_poses`` instants spread over the ``valid`` saved points (a ``(n_save,)`` bool mask)."""
    valid = np.flatnonzero(valid)
    idx = valid[np.linspace(0, len(valid) - 1, n_poses).round().astype(int)]
    arrays["shapes"] = np.asarray(_robot_shapes(scenario.plant, jnp.asarray(arrays["q"][idx])))
    arrays["pose_times"] = arrays["t"][idx]
    return arrays


def hash_tree(h, obj, structure: bool = True) -> None:
    """Feed a pytree into the :mod:`hashlib` object ``h``: its array structure (unless
    ``structure`` is False: the tuning fingerprint, as it was before this function), the ``repr``
    of its static part, and each array leaf's dtype, shape and bytes (every number counts)."""
    arrays, static = eqx.partition(obj, eqx.is_array)
    if structure:
        h.update(str(jax.tree.structure(arrays)).encode())
    h.update(repr(static).encode())
    for leaf in jax.tree.leaves(arrays):
        a = np.asarray(leaf)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())


def run_fingerprint(rc: RunConfig) -> str:
    """A hash of everything that decides a run's results: the scenario as built and the solver
    settings (not the name or the source)."""
    h = hashlib.sha256()
    hash_tree(h, rc.scenario)
    h.update(repr(rc.solver).encode())
    return h.hexdigest()


def save_run(out: Path, result: RunResult, scenario: Scenario, arrays: dict[str, np.ndarray] | None = None) -> dict[str, Path]:
    """Write ``summary.json``, ``trajectory.npz`` and the figures of one run into ``out``;
    ``arrays`` is the run's :func:`trajectory_arrays` if the caller has them already."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if arrays is None:
        arrays = trajectory_arrays(result, scenario)
    summary = {"name": result.name, "metrics": to_jsonable(result.metrics)}
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    buf = io.BytesIO()
    np.savez(buf, **{k: v for k, v in arrays.items() if k not in ("shapes", "pose_times")})
    atomic_write_bytes(out / "trajectory.npz", buf.getvalue())
    obst = None
    if scenario.obstacles is not None:
        o = scenario.obstacles
        obst = (np.asarray(o.centers), np.asarray(o.r), np.asarray(o.R))
    figs = save_run_figures(out, arrays, scenario.plant.structure.kinds, obst, result.name)
    return {"summary": out / "summary.json", "trajectory": out / "trajectory.npz", "figures": figs}
