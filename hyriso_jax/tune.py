"""Gain tuning by gradient descent through the closed-loop solve (``hyriso tune``): the
training loop, its checkpoints and its report.

The gains and their parameterisation are :mod:`hyriso_jax.gains`, the objective
:mod:`hyriso_jax.objective`.  The optimiser is optax: clipping by global norm, Adam on a
learning-rate schedule, wrapped in ``optax.apply_if_finite`` (a step with a non-finite gradient
is skipped, not applied).  :func:`run_tuning` checkpoints every k steps (one atomically written
file) and an interrupted run resumes from the last checkpoint with a history identical to an
uninterrupted run on the same number of devices (each step's batch is sharded over
``jax.devices()``; the checkpoint records their count and a resume on another count warns).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import io
import json
import math
import threading
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .gains import (  # noqa: F401  (the tuner's public names, re-exported)
    TUNABLE,
    GainSpec,
    TuneError,
    apply_gains,
    check_specs,
    gain_values,
    initial_z,
    read_gain,
    write_gain,
)
from .objective import (  # noqa: F401
    LOSS_TERMS,
    Objective,
    TrackingCost,
    TuningProblem,
    _compile_batch_loss,
    _lower_loss_and_grad,
    batch_loss,
    loss_and_grad,
    make_objective,
    make_problem,
    reverse_mode_solver,
    sample_scenario,
    solve_costs,
)
from .plotting import save_ecdf
from .runner import RunConfig, atomic_write_bytes, atomic_write_text, hash_tree, remove_stale_temporaries, to_jsonable
from .simulation import Scenario
from .sweep import SweepConfig, _compile_chunk, load_results, run_sweep
from .xla_flags import filter_jit

SCHEDULES = ("constant", "cosine", "warmup_cosine")
GRAD_NORM_WARNING = 1e6  # a larger gradient norm (w.r.t. the unconstrained gains) is reported as suspect


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    """The training loop's settings (:func:`make_optimizer`, :func:`run_tuning`): at most ``steps``
    Adam steps on the ``schedule`` (``SCHEDULES``; ``warmup`` steps for the warm-up one) from
    ``learning_rate``, gradients clipped to global norm ``clip``; stop early after ``patience``
    steps without a relative improvement of ``min_delta``; a checkpoint every ``checkpoint_every``
    steps; ``max_bad_steps`` consecutive non-finite gradients are skipped before giving up.  Every
    field is validated here (a :class:`TuneError` naming it)."""

    steps: int = 100
    learning_rate: float = 0.05
    schedule: str = "cosine"
    warmup: int = 0
    clip: float = 1.0
    patience: int = 25
    min_delta: float = 1e-4  # relative improvement that resets the patience counter
    checkpoint_every: int = 5
    max_bad_steps: int = 5  # consecutive non-finite gradients before apply_if_finite gives up

    def __post_init__(self):
        for k in ("steps", "patience", "checkpoint_every", "max_bad_steps"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise TuneError(f"optimizer.{k}: expected an integer >= 1, got {v!r}")
        if isinstance(self.warmup, bool) or not isinstance(self.warmup, int) or not 0 <= self.warmup < self.steps:
            raise TuneError(f"optimizer.warmup: expected an integer in [0, steps), got {self.warmup!r}")
        for k in ("learning_rate", "clip"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TuneError(f"optimizer.{k}: expected a number > 0, got {v!r}")
        if not (isinstance(self.min_delta, (int, float)) and self.min_delta >= 0):
            raise TuneError(f"optimizer.min_delta: expected a number >= 0, got {self.min_delta!r}")
        if self.schedule not in SCHEDULES:
            raise TuneError(f"optimizer.schedule: unknown {self.schedule!r}; allowed: {list(SCHEDULES)}")


@functools.lru_cache(maxsize=32)
def make_optimizer(cfg: OptimizerConfig) -> optax.GradientTransformation:
    """Clip by global norm → Adam on the schedule, inside ``apply_if_finite``.  Cached, so that
    equal configs give the same object (and the same compiled training step)."""
    lr = cfg.learning_rate
    if cfg.schedule == "constant":
        sched = optax.constant_schedule(lr)
    elif cfg.schedule == "cosine":
        sched = optax.cosine_decay_schedule(lr, cfg.steps, alpha=0.1)
    else:
        sched = optax.warmup_cosine_decay_schedule(0.1 * lr, lr, max(cfg.warmup, 1), cfg.steps, 0.1 * lr)
    opt = optax.chain(optax.clip_by_global_norm(cfg.clip), optax.adam(sched))
    return optax.apply_if_finite(opt, cfg.max_bad_steps)


@eqx.filter_jit
def _apply_update(g, opt_state, z, optimizer):
    updates, opt_state = optimizer.update(g, opt_state, z)
    gnorm = jnp.sqrt(sum(jnp.sum(x * x) for x in jax.tree.leaves(g)))
    return optax.apply_updates(z, updates), opt_state, gnorm


def train_step(z, opt_state, problem: TuningProblem, indices, optimizer, n_devices: int | None = None):
    """One optimiser step: ``(z, opt_state, loss, mean terms, gradient norm)``; the loss is that
    of the gains *before* the step.  The gradient is the same compiled call as ``loss_and_grad``."""
    (loss, (mean, _)), g = loss_and_grad(z, problem, indices, n_devices)
    z, opt_state, gnorm = _apply_update(g, opt_state, z, optimizer)
    return z, opt_state, loss, mean, gnorm


# --- the tuning loop ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TuningScenario:
    """A further scenario of a multi-scenario job (``[[scenarios]]``): its own run (plant, task,
    disturbance, subtasks), objective and plants, the same tuned gains.  The job's loss is
    ``weight × mean loss`` summed over its scenarios."""

    name: str
    problem: TuningProblem
    samples: int
    weight: float
    run_path: str
    horizon: float | None = None


@dataclasses.dataclass
class TuneConfig:
    """A validated tuning job (``load_tune`` builds it from TOML).

    The job's own run (``problem``, ``samples``, ``run_path``, ``horizon``) is its first scenario,
    of weight ``weight``; ``scenarios`` are further ones (:class:`TuningScenario`), tuned with the
    same gains for the weighted sum of their losses."""

    name: str
    problem: TuningProblem
    optimizer: OptimizerConfig
    samples: int  # training batch: samples 0 … samples−1 of (model, seed)
    eval_samples: int
    eval_seed: int
    run_path: str  # the run file whose scenario is tuned (best_gains.toml builds on it)
    horizon: float | None  # the horizon override, if any
    raw: dict
    source: str = "<tune>"
    uncertainty_raw: dict = dataclasses.field(default_factory=dict)
    weight: float = 1.0
    scenarios: tuple[TuningScenario, ...] = ()

    @property
    def multi(self) -> bool:
        """Whether the job is more than its own run at weight 1 (a multi-scenario loss)."""
        return bool(self.scenarios) or self.weight != 1.0

    @property
    def label(self) -> str:
        """The name of the job's own scenario (its run file's name)."""
        return Path(self.run_path).stem

    def tasks(self) -> list[TuningScenario]:
        """Every scenario of the job, its own first."""
        own = TuningScenario(self.label, self.problem, self.samples, self.weight, self.run_path, self.horizon)
        return [own, *self.scenarios]

    def for_scenario(self, task: TuningScenario) -> TuneConfig:
        """The single-scenario job of one of this job's scenarios (for its evaluation and gain file)."""
        return dataclasses.replace(self, name=f"{self.name}_{task.name}", problem=task.problem, samples=task.samples,
                                   run_path=task.run_path, horizon=task.horizon, weight=1.0, scenarios=())


def _fingerprint(cfg: TuneConfig) -> str:
    h = hashlib.sha256()
    hash_tree(h, cfg.problem, structure=False)  # (the bytes of earlier versions: folders resume)
    h.update(repr((cfg.optimizer, cfg.samples)).encode())
    if cfg.multi:
        h.update(repr(cfg.weight).encode())
        for t in cfg.scenarios:
            h.update(repr((t.name, t.samples, t.weight)).encode())
            hash_tree(h, t.problem, structure=False)
    return h.hexdigest()


def job_loss_and_grad(z, cfg: TuneConfig, n_devices: int | None = None):
    """``(loss, mean terms, {scenario: loss}, ∂loss/∂z)`` of the whole job: Σ weight × mean loss
    over its scenarios (:meth:`TuneConfig.tasks`), each scenario's loss and gradient one
    compiled call (:func:`loss_and_grad`)."""
    loss, mean, per, grad = 0.0, None, {}, None
    for t in cfg.tasks():
        (l_t, (m_t, _)), g_t = loss_and_grad(z, t.problem, np.arange(t.samples), n_devices)
        w = t.weight
        per[t.name] = l_t
        loss = loss + w * l_t
        mean = {k: w * v for k, v in m_t.items()} if mean is None else {k: mean[k] + w * m_t[k] for k in mean}
        grad = jax.tree.map(lambda g: w * g, g_t) if grad is None else jax.tree.map(lambda a, b: a + w * b, grad, g_t)
    return loss, mean, per, grad


def _row(step, loss, mean, gnorm, z, specs, per=None) -> dict[str, Any]:
    row: dict[str, Any] = {"step": step, "loss": float(loss)}
    row.update({k: float(mean[k]) for k in LOSS_TERMS})
    if per is not None and len(per) > 1:
        row.update({f"loss_{name}": float(v) for name, v in per.items()})
    row["grad_norm"] = float(gnorm)
    for name, v in gain_values(z, specs).items():
        v = np.asarray(v).reshape(-1)
        if v.size == 1:
            row[name] = float(v[0])
        else:
            row.update({f"{name}_{i + 1}": float(x) for i, x in enumerate(v)})
    return row


def _save_checkpoint(path: Path, state: dict, meta: dict) -> None:
    """One file, written atomically: the optimiser state's leaves (``eqx.tree_serialise_leaves``)
    and the history as JSON."""
    leaves = io.BytesIO()
    eqx.tree_serialise_leaves(leaves, state)
    buf = io.BytesIO()
    np.savez(buf, meta=np.asarray(json.dumps(meta)), state=np.frombuffer(leaves.getvalue(), np.uint8))
    atomic_write_bytes(path, buf.getvalue())


def _load_checkpoint(path: Path, template: dict) -> tuple[dict, dict]:
    with np.load(path) as f:
        if "state" not in f:
            raise TuneError(f"{path}: a checkpoint of an earlier version of hyriso_jax; use another --out folder")
        meta = json.loads(str(f["meta"]))
        raw = f["state"].tobytes()
    return eqx.tree_deserialise_leaves(io.BytesIO(raw), template), meta


def run_tuning(cfg: TuneConfig, out: str | Path, steps: int | None = None, progress: bool = True,
               stop_after: int | None = None, evaluate: bool = True, write_gains=None,
               compile_ahead: bool = True) -> dict[str, Any]:
    """Run (or resume) a tuning job into ``out``; returns the summary (also in ``summary.json``).

    Writes ``history.csv``, ``checkpoint.npz`` (every ``checkpoint_every`` steps), at the end
    the held-out evaluation, ``loss.png`` and ``report.md``; with ``write_gains(cfg, scenario,
    name, summary) -> str`` (the CLI passes :func:`hyriso_jax.config.gains_toml`) also
    ``best_gains.toml`` / ``initial_gains.toml``.  ``stop_after`` ends the call after that many
    new steps *without* writing a checkpoint, as a kill would (for tests of resumption).

    With ``evaluate`` and ``compile_ahead``, the training's gradient is traced first, then a
    thread compiles the evaluation's programs while the gradient compiles and the training runs
    (:func:`_compile_evaluation`).  They are the programs the evaluation would otherwise compile
    for itself, so the results are the same; XLA compiles without holding Python's lock, mostly
    on a core the gradient's compile leaves idle.  It costs the memory of one more compile at a
    time; interrupted, the thread starts no further compile and the process ends once the one
    under way has finished.
    """

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    opt_cfg = cfg.optimizer if steps is None else dataclasses.replace(cfg.optimizer, steps=int(steps))
    problem, specs = cfg.problem, cfg.problem.specs
    optimizer = make_optimizer(opt_cfg)
    z0 = initial_z(specs, problem.nominal)
    fp = _fingerprint(dataclasses.replace(cfg, optimizer=opt_cfg))
    state = {"z": z0, "opt_state": optimizer.init(z0), "best_z": z0}
    devices = len(jax.devices())  # the batch is sharded over them (loss_and_grad)
    meta = {"fingerprint": fp, "step": 0, "history": [], "best_loss": math.inf, "best_step": -1, "name": cfg.name,
            "devices": devices}
    ckpt = out / "checkpoint.npz"
    remove_stale_temporaries(out)  # a checkpoint a killed run was writing when it died
    if ckpt.exists():
        state_c, meta_c = _load_checkpoint(ckpt, state)
        if meta_c.get("fingerprint") != fp:
            raise TuneError(f"{out}: holds a different tuning job (config, samples or steps differ); "
                            "use another --out folder or delete this one")
        state, meta = state_c, meta_c
        if meta.get("devices") != devices:
            ran = f"ran on {meta['devices']} devices" if "devices" in meta else "do not record their device count"
            warnings.warn(f"{out}: the checkpoint's steps {ran} and these run on {devices}; a sample's solve agrees "
                          "across device counts only to rounding (explicit solvers) or to about the solver's "
                          "tolerance (implicit ones), so the resumed history may differ from an uninterrupted "
                          "run's in the last digits", stacklevel=2)
        meta["devices"] = devices
    train_idx = np.arange(cfg.samples)
    ahead = None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=opt_cfg.steps, initial=meta["step"], desc=f"tune {cfg.name}", unit="step")
    t0 = time.perf_counter()
    new = 0
    z, opt_state = state["z"], state["opt_state"]
    stopped_early = False
    try:
        if evaluate and compile_ahead:
            # the training's gradients traced first (Python's lock is free again once they compile)
            steps_ahead = meta["step"] < opt_cfg.steps and not _patience_spent(meta, opt_cfg) and stop_after != 0
            lowered = [_lower_loss_and_grad(z, t.problem, np.arange(t.samples)) for t in cfg.tasks()] if steps_ahead else []
            ahead = _Ahead(_compile_evaluation, cfg, jax.device_get(z0))
            for program in lowered:
                program.compile()  # the program the first step's call then runs
        while meta["step"] < opt_cfg.steps:
            if _patience_spent(meta, opt_cfg):
                stopped_early = True
                break
            if stop_after is not None and new >= stop_after:
                _finish(ahead, cancel=True)
                return {"complete": False, "step": meta["step"]}
            z_before = z
            if cfg.multi:
                loss, mean, per, g = job_loss_and_grad(z, cfg)
                z, opt_state, gnorm = _apply_update(g, opt_state, z, optimizer)
            else:
                z, opt_state, loss, mean, gnorm = train_step(z, opt_state, problem, train_idx, optimizer)
                per = None
            loss = float(loss)
            row = _row(meta["step"], loss, mean, gnorm, z_before, specs, per)  # the loss of the gains before the step
            meta["history"].append(row)
            if math.isfinite(loss) and loss < meta["best_loss"] * (1.0 - opt_cfg.min_delta):
                meta["best_loss"], meta["best_step"] = loss, meta["step"]
                state["best_z"] = z_before
            meta["step"] += 1
            new += 1
            if bar is not None:  # the loss and its nonzero terms
                terms = {k: f"{row[k]:.3g}" for k in LOSS_TERMS if row[k] != 0.0}
                bar.set_postfix(loss=f"{loss:.4g}", **terms)
                bar.update(1)
            if meta["step"] % opt_cfg.checkpoint_every == 0:
                state.update(z=z, opt_state=opt_state)
                _save_checkpoint(ckpt, state, meta)
    except BaseException:
        if ahead is not None:
            ahead.stop.set()  # the compile under way ends; the thread starts no other
        raise
    finally:
        if bar is not None:
            bar.close()
    state.update(z=z, opt_state=opt_state)
    _save_checkpoint(ckpt, state, meta)
    _write_history(out / "history.csv", meta["history"])
    wall = time.perf_counter() - t0
    timing_path = out / "timing.json"
    prev = json.loads(timing_path.read_text())["wall_s"] if timing_path.exists() else 0.0
    atomic_write_text(timing_path, json.dumps({"wall_s": prev + wall}))
    # on the host from here: the evaluation's own programs (nominal terms, sweeps) then see the
    # initial and the tuned gains in one placement, whatever devices the training ran on
    z0, best_z = jax.device_get((z0, state["best_z"]))
    _finish(ahead)
    summary: dict[str, Any] = {
        "name": cfg.name, "gradient": cfg.problem.gradient, "steps": meta["step"], "stopped_early": stopped_early or meta["step"] < opt_cfg.steps,
        "best_step": meta["best_step"], "best_loss": meta["best_loss"],
        "initial_loss": meta["history"][0]["loss"] if meta["history"] else math.nan,
        "initial_gains": _plain(gain_values(z0, specs)), "best_gains": _plain(gain_values(best_z, specs)),
        "skipped_steps": int(sum(not math.isfinite(r["loss"]) or not math.isfinite(r["grad_norm"]) for r in meta["history"])),
        "tuning_wall_s": prev + wall, "devices": devices,
        "max_grad_norm": max((r["grad_norm"] for r in meta["history"]), default=math.nan),
    }
    # the derivative of a stiff explicit solve can be unstable on long horizons: say so loudly
    summary["gradient_suspect"] = bool(not summary["max_grad_norm"] < GRAD_NORM_WARNING)
    # the nominal plant's loss terms under the tuned gains (what `hyriso run best_gains.toml` gives)
    summary["nominal_terms"] = _nominal_terms(problem, best_z)
    best_sc = apply_gains(problem.nominal, best_z, specs)
    if write_gains is not None:
        atomic_write_text(out / "best_gains.toml", write_gains(cfg, best_sc, f"{cfg.name}_tuned", summary))
        atomic_write_text(out / "initial_gains.toml", write_gains(cfg, problem.nominal, f"{cfg.name}_initial", summary))
    if evaluate:
        summary["evaluation"] = _evaluate(cfg, out, z0, best_z, progress)
    if cfg.scenarios:  # each further scenario: its gain files and held-out evaluation in scenarios/<name>/
        summary["scenarios"] = {}
        for t in cfg.scenarios:
            sub, one = out / "scenarios" / t.name, cfg.for_scenario(t)
            sub.mkdir(parents=True, exist_ok=True)
            if write_gains is not None:
                atomic_write_text(sub / "best_gains.toml", write_gains(one, apply_gains(t.problem.nominal, best_z, specs),
                                                                       f"{one.name}_tuned", summary))
            res = {"weight": t.weight, "samples": t.samples, "nominal_terms": _nominal_terms(t.problem, best_z)}
            if evaluate:
                res["evaluation"] = _evaluate(one, sub, z0, best_z, progress)
            summary["scenarios"][t.name] = res
    atomic_write_text(out / "summary.json", json.dumps(to_jsonable(summary), indent=2))
    _write_report(out, cfg, summary, meta["history"])
    return summary


def _patience_spent(meta: dict, opt_cfg: OptimizerConfig) -> bool:
    """Whether ``patience`` steps have passed without improvement (early stopping)."""
    return meta["best_step"] >= 0 and meta["step"] - max(meta["best_step"], 0) >= opt_cfg.patience


def _plain(d):
    return {k: (np.asarray(v).tolist()) for k, v in d.items()}


@filter_jit
def _nominal_terms_jit(problem, z):
    sc = apply_gains(problem.nominal, z, problem.specs)
    return solve_costs(sc, problem.objective, problem.solver)


def _compile_nominal_terms(problem, z) -> None:
    _nominal_terms_jit.lower(problem, z).compile()


def _nominal_terms(problem, z) -> dict[str, float]:
    return {k: float(v) for k, v in _nominal_terms_jit(problem, z).items() if k in ("total",) + LOSS_TERMS}


def _write_history(path: Path, rows: list[dict]) -> None:
    if not rows:
        atomic_write_text(path, "")
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(path, buf.getvalue())


def read_history(path: str | Path) -> list[dict[str, float]]:
    """``history.csv`` as a list of rows (floats; ``step`` as int)."""
    with open(path) as fh:
        return [{k: (int(v) if k == "step" else float(v)) for k, v in r.items()} for r in csv.DictReader(fh)]


def held_out_sweep(cfg: TuneConfig, sc: Scenario, name: str) -> SweepConfig:
    """The sweep of ``sc``'s controller over the tuner's held-out samples (``eval_seed``)."""
    run = RunConfig(name, sc, cfg.problem.solver, cfg.source)
    return SweepConfig(name, run, {"controller": sc.controller}, cfg.problem.model, cfg.eval_samples,
                       min(cfg.eval_samples, 64), cfg.eval_seed, cfg.source, {"tuning": cfg.name, "gains": name})


def _gains_sweep(cfg: TuneConfig, z, label: str) -> SweepConfig:
    """The held-out sweep of the gains ``z`` (``label``: ``"initial"`` or ``"tuned"``)."""
    return held_out_sweep(cfg, apply_gains(cfg.problem.nominal, z, cfg.problem.specs), f"{cfg.name}_{label}")


def _held_out_problem(cfg: TuneConfig) -> TuningProblem:
    """The tuning problem on the held-out samples (``eval_seed``)."""
    return dataclasses.replace(cfg.problem, seed=jnp.asarray(cfg.eval_seed, jnp.uint32))


def _compile_evaluation(cfg: TuneConfig, z0, stop: threading.Event) -> None:
    """Compile, without running them, the programs of the end of :func:`run_tuning` for the job
    and each further scenario: the nominal terms, the held-out loss and the held-out sweep's
    chunk.  ``z0`` is the initial gains on the host, as the evaluation passes them; only the
    programs' structure and shapes matter.  None of the compiled programs runs here (only the
    few eager single-device operations that build their arguments), so no collective of this
    thread's can interleave with the training's.  Stops before the next compile once ``stop``
    is set.  JAX settings local to the calling thread (``with jax.enable_x64():``) do not reach
    this one; the evaluation then compiles for itself."""
    for one in [cfg] + [cfg.for_scenario(t) for t in cfg.scenarios]:
        for compile_one, args in ((_compile_nominal_terms, (one.problem, z0)),
                                  (_compile_batch_loss, (z0, _held_out_problem(one), np.arange(one.eval_samples))),
                                  (_compile_chunk, (_gains_sweep(one, z0, "initial"),))):
            if stop.is_set():
                return
            compile_one(*args)


class _Ahead:
    """``fn(*args, stop)`` in a thread of its own, ``stop`` a :class:`threading.Event` it checks
    between its compiles."""

    def __init__(self, fn, *args):
        self.stop = threading.Event()
        pool = ThreadPoolExecutor(1, thread_name_prefix="hyriso-compile")
        self.future: Future = pool.submit(fn, *args, self.stop)
        pool.shutdown(wait=False)  # the thread ends with fn


def _finish(ahead: _Ahead | None, cancel: bool = False) -> None:
    """Wait for the evaluation's compiles (``cancel``: after the one under way); if one failed,
    warn: the evaluation then compiles (and reports the error of) that program itself.  An
    interrupt while waiting cancels the rest."""
    if ahead is None:
        return
    if cancel:
        ahead.stop.set()
    try:
        ahead.future.result()
    except Exception as exc:
        warnings.warn(f"compiling the evaluation during the training failed ({type(exc).__name__}: {exc}); "
                      "the evaluation compiles its programs as it runs them", RuntimeWarning, stacklevel=3)
    except BaseException:  # KeyboardInterrupt while waiting: start no further compile
        ahead.stop.set()
        raise


def _evaluate(cfg: TuneConfig, out: Path, z0, best_z, progress: bool) -> dict[str, Any]:
    """Initial vs tuned gains on held-out samples (``eval_seed``): the objective's terms and the
    sweep statistics of both, paired by sample."""
    held = _held_out_problem(cfg)
    res: dict[str, Any] = {"eval_seed": cfg.eval_seed, "eval_samples": cfg.eval_samples}
    per = {}
    for label, z in (("initial", z0), ("tuned", best_z)):
        loss, (mean, per_s) = batch_loss(z, held, np.arange(cfg.eval_samples))
        res[f"{label}_loss"] = float(loss)
        res[f"{label}_terms"] = {k: float(v) for k, v in mean.items()}
        per[label] = np.asarray(per_s["total"])
    res["fraction_tuned_better"] = float(np.mean(per["tuned"] < per["initial"]))
    sweeps = {}
    for label, z in (("initial", z0), ("tuned", best_z)):
        summ = run_sweep(_gains_sweep(cfg, z, label), out / "evaluation" / label, progress=progress)
        ctrl = next(iter(summ["controllers"].values()))
        sweeps[label] = load_results(out / "evaluation" / label)
        res[f"{label}_sweep"] = {"failure_rate": ctrl["failure_rate"], "collision_rate": ctrl["collision_rate"],
                                 "body_collision_rate": ctrl["body_collision_rate"],
                                 "rms_error": ctrl["metrics"].get("rms_error"),
                                 "rms_error_after_transient": ctrl["metrics"].get("rms_error_after_transient"),
                                 "effort": ctrl["metrics"].get("effort")}
    a = next(k for k in sweeps["tuned"] if k.endswith("/rms_error"))
    b = next(k for k in sweeps["initial"] if k.endswith("/rms_error"))
    ok = (sweeps["tuned"][a.replace("rms_error", "status")] == 0) & (sweeps["initial"][b.replace("rms_error", "status")] == 0)
    xa, xb = sweeps["tuned"][a][ok], sweeps["initial"][b][ok]
    res["paired_rms_error"] = {"n": int(ok.sum()), "fraction_tuned_better": float(np.mean(xa < xb)) if ok.any() else math.nan,
                               "median_difference_tuned_minus_initial": float(np.median(xa - xb)) if ok.any() else math.nan}
    res["_ecdf"] = {"initial": np.sort(xb).tolist(), "tuned": np.sort(xa).tolist()}
    return res


def _write_report(out: Path, cfg: TuneConfig, summary: dict, history: list[dict]) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.4))
    ax = fig.add_subplot()
    steps = [r["step"] for r in history]
    ax.plot(steps, [r["loss"] for r in history], label="training loss")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=110)
    ev = summary.get("evaluation")
    lines = [f"# Tuning {cfg.name}", "",
             f"{summary['steps']} steps ({'early stop' if summary['stopped_early'] else 'all steps'}), "
             f"{summary['skipped_steps']} skipped (non-finite), {summary['tuning_wall_s']:.1f} s of compute; "
             f"training batch: {cfg.samples} samples of seed {int(cfg.problem.seed)}.", "",
             f"Training loss {summary['initial_loss']:.6g} → {summary['best_loss']:.6g} (best step {summary['best_step']}).", "",
             f"Gradients by {cfg.problem.gradient} mode.", "",
             *([f"**Warning:** the gradient norm reached {summary['max_grad_norm']:.3g}: the gradient through the solve "
                "is probably unstable (a stiff loop under an explicit solver on a long horizon); check it against "
                "finite differences, use the loop's implicit solver with forward mode, or shorten the horizon.", ""]
               if summary["gradient_suspect"] else []),
             "| gain | initial | tuned |", "|---|---|---|"]
    for k in summary["initial_gains"]:
        lines.append(f"| {k} | {np.round(summary['initial_gains'][k], 6).tolist()} | {np.round(summary['best_gains'][k], 6).tolist()} |")
    lines += ["", "![loss](loss.png)", ""]
    if ev:
        save_ecdf(out / "before_after_ecdf.png", ev.pop("_ecdf"), "RMS tracking error [m] (held-out samples)")
        lines += [f"## Held-out evaluation ({ev['eval_samples']} samples, seed {ev['eval_seed']})", "",
                  "| | loss | error term | effort term | collision term | failure rate | RMS error p50 | p95 |",
                  "|---|---|---|---|---|---|---|---|"]
        for label in ("initial", "tuned"):
            t, s = ev[f"{label}_terms"], ev[f"{label}_sweep"]
            r = s["rms_error"] or {"p50": math.nan, "p95": math.nan}
            lines.append(f"| {label} | {ev[f'{label}_loss']:.5g} | {t['error']:.5g} | {t['effort']:.5g} | {t['collision']:.5g} | "
                         f"{s['failure_rate']:.3g} | {r['p50']:.4g} | {r['p95']:.4g} |")
        p = ev["paired_rms_error"]
        lines += ["", f"Paired on the same held-out samples: the tuned gains have the lower RMS error on "
                  f"{100 * p['fraction_tuned_better']:.0f} % of the {p['n']} samples that both solved (median difference "
                  f"{p['median_difference_tuned_minus_initial']:.4g} m) and the lower objective on "
                  f"{100 * ev['fraction_tuned_better']:.0f} % of all {ev['eval_samples']}.", "",
                  "![before/after](before_after_ecdf.png)", "",
                  "The evaluation sweeps are in `evaluation/initial` and `evaluation/tuned`"
                  + (" (`hyriso sweep best_gains.toml --out DIR` repeats the tuned one)." if (out / "best_gains.toml").exists()
                     else ".")]
    for name, res in summary.get("scenarios", {}).items():
        ev = res.get("evaluation")
        lines += ["", f"## Scenario {name} (weight {res['weight']:g}, {res['samples']} training samples)", ""]
        if not ev:
            continue
        ev.pop("_ecdf", None)
        lines += [f"Held out: {ev['eval_samples']} samples, seed {ev['eval_seed']}.", "",
                  "| | loss | error term | failure rate | RMS error p50 | p95 |", "|---|---|---|---|---|---|"]
        for label in ("initial", "tuned"):
            t, sw = ev[f"{label}_terms"], ev[f"{label}_sweep"]
            r = sw["rms_error"] or {"p50": math.nan, "p95": math.nan}
            lines.append(f"| {label} | {ev[f'{label}_loss']:.5g} | {t['error']:.5g} | {sw['failure_rate']:.3g} | "
                         f"{r['p50']:.4g} | {r['p95']:.4g} |")
        lines += ["", f"The evaluation sweeps and `best_gains.toml` are in `scenarios/{name}/`."]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
