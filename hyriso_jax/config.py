"""TOML → validated library objects.  The only module that reads configuration files.

Every error is a :class:`ConfigError` that names the file, the field and what is allowed, and is
raised before anything is computed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Mapping

from .robot import LinkSpec, Robot, RobotError, builtin_robot, make_robot, BUILTIN_ROBOTS


class ConfigError(ValueError):
    """A configuration file is malformed: the message names the file and the field."""


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _check_keys(where: str, table: Mapping[str, Any], allowed: set[str], required: set[str] = frozenset()):
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {missing}")


_LINK_KEYS = {f.name for f in LinkSpec.__dataclass_fields__.values()}
_ROBOT_KEYS = {"name", "description", "links", "groups", "shared", "end_effector_mass", "gravity"}


def robot_from_dict(data: Mapping[str, Any], source: str = "<robot>") -> Robot:
    """Build a robot from a parsed TOML table (see ``configs/robots/*.toml`` for the format).

    ``source`` names the file in error messages.
    """
    if "builtin" in data:
        _check_keys(source, data, {"builtin"})
        try:
            return builtin_robot(data["builtin"])
        except RobotError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    _check_keys(source, data, _ROBOT_KEYS, {"links", "groups"})
    links_raw = data["links"]
    if not isinstance(links_raw, list) or not links_raw:
        raise ConfigError(f"{source}: links: expected a non-empty array of tables [[links]]")
    links = []
    for i, ln in enumerate(links_raw):
        where = f"{source}: links[{i}]"
        if not isinstance(ln, dict):
            raise ConfigError(f"{where}: expected a table")
        _check_keys(where, ln, _LINK_KEYS, {"kind", "joint", "length", "mass"})
        links.append(LinkSpec(**ln))
    groups = data["groups"]
    if not isinstance(groups, dict):
        raise ConfigError(f"{source}: groups: expected a table of group name = gain")
    try:
        return make_robot(
            links,
            groups,
            end_effector_mass=data.get("end_effector_mass"),
            shared=data.get("shared", {}),
            gravity=data.get("gravity", (0.0, 0.0)),
            name=data.get("name", Path(source).stem),
        )
    except RobotError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_robot(path_or_name: str | Path) -> Robot:
    """A robot from a TOML file, or a built-in by name (one of ``BUILTIN_ROBOTS``)."""
    if isinstance(path_or_name, str) and path_or_name in BUILTIN_ROBOTS:
        return builtin_robot(path_or_name)
    return robot_from_dict(read_toml(path_or_name), str(path_or_name))


# ---------------------------------------------------------------------------------------------
# Run configurations (scenario + solver)
# ---------------------------------------------------------------------------------------------

import ast as _ast
import math as _math

import numpy as _np


def _number(where: str, value) -> float:
    """A number, or a string arithmetic expression in numbers and ``pi`` (e.g. ``"-pi/16"``)."""
    if isinstance(value, bool):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        try:
            node = _ast.parse(value, mode="eval").body
            return float(_eval_expr(node))
        except (SyntaxError, ValueError, ZeroDivisionError):
            pass
    raise ConfigError(f"{where}: expected a number or an expression in numbers and pi (e.g. \"-pi/16\"), got {value!r}")


def _eval_expr(node):
    if isinstance(node, _ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return node.value
    if isinstance(node, _ast.Name) and node.id in ("pi", "inf"):
        return _math.pi if node.id == "pi" else _math.inf
    if isinstance(node, _ast.UnaryOp) and isinstance(node.op, (_ast.USub, _ast.UAdd)):
        v = _eval_expr(node.operand)
        return -v if isinstance(node.op, _ast.USub) else v
    if isinstance(node, _ast.BinOp) and isinstance(node.op, (_ast.Add, _ast.Sub, _ast.Mult, _ast.Div, _ast.Pow)):
        a, b = _eval_expr(node.left), _eval_expr(node.right)
        return {_ast.Add: a + b, _ast.Sub: a - b, _ast.Mult: a * b, _ast.Div: a / b if b else _math.nan, _ast.Pow: a**b}[type(node.op)]
    raise ValueError("unsupported expression")


def _vector(where: str, value, n: int | None = None) -> _np.ndarray:
    if not isinstance(value, list):
        raise ConfigError(f"{where}: expected an array of numbers, got {value!r}")
    out = _np.array([_number(f"{where}[{i}]", v) for i, v in enumerate(value)])
    if n is not None and out.shape != (n,):
        raise ConfigError(f"{where}: expected {n} numbers, got {len(value)}")
    return out


def _scalar_or_vector(where: str, value):
    return _vector(where, value) if isinstance(value, list) else _number(where, value)


def _positive(where: str, x):
    arr = _np.asarray(x, dtype=float)
    if _np.any(arr <= 0):
        raise ConfigError(f"{where}: must be > 0, got {arr.tolist()}")
    return x


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_run_toml(path: str | Path) -> dict[str, Any]:
    """Read a run config, resolving ``base = "other.toml"`` (relative to the file) by deep merge."""
    path = Path(path)
    data = read_toml(path)
    seen = {path.resolve()}
    current = path  # each base is relative to the file that names it
    while "base" in data:
        base_path = (current.parent / data.pop("base")).resolve()
        if base_path in seen:
            raise ConfigError(f"{current}: base: circular reference to {base_path}")
        seen.add(base_path)
        data = _deep_merge(read_toml(base_path), data)
        current = base_path
    return data


_RUN_KEYS = {"name", "description", "robot", "horizon", "q0", "qd0", "reference", "controller", "disturbance",
             "obstacles", "joint_limits", "solver", "sweep"}  # [sweep]: used by load_sweep only
_REF_KEYS = {"circle": {"kind", "center", "radii", "omega", "phase"},
             "waypoints": {"kind", "times", "points"},
             "setpoint": {"kind", "point"},
             "paper_circle": {"kind"}, "paper_lines": {"kind"}}
_CTRL_KEYS = {"kind", "lam", "ks", "gamma", "rho", "eps", "theta0", "nominal_robot", "feedforward",
              "pinv_threshold", "pinv_max_damping", "adaptation_gains"}
_SOLVER_KEYS = {"solver", "rtol", "atol", "max_steps", "n_save", "dt0", "sigma_stop", "qd_stop", "checkpoints"}


class RunConfig:
    """A validated run: ``scenario`` (the pytree ``simulate`` takes), ``solver`` and ``name``."""

    def __init__(self, name, scenario, solver, source):
        self.name, self.scenario, self.solver, self.source = name, scenario, solver, source

    def __repr__(self):
        return f"RunConfig({self.name!r} from {self.source})"


def _resolve_robot(spec, base_dir: Path, where: str):
    if spec in BUILTIN_ROBOTS:
        return builtin_robot(spec)
    for cand in (base_dir / spec, Path(spec)):
        if cand.is_file():
            return robot_from_dict(read_toml(cand), str(cand))
    raise ConfigError(f"{where}: {spec!r} is neither a built-in robot ({sorted(BUILTIN_ROBOTS)}) nor a robot TOML file")


def _reference(where: str, d: dict):
    from . import references as R

    kind = d.get("kind")
    if kind not in _REF_KEYS:
        raise ConfigError(f"{where}.kind: unknown reference {kind!r}; allowed: {sorted(_REF_KEYS)}")
    _check_keys(where, d, _REF_KEYS[kind])
    if kind == "paper_circle":
        return R.paper_circle()
    if kind == "paper_lines":
        return R.paper_lines()
    if kind == "circle":
        kw = {}
        if "center" in d:
            kw["center"] = _vector(f"{where}.center", d["center"], 2)
        if "radii" in d:
            kw["radii"] = _vector(f"{where}.radii", d["radii"], 2)
        for k in ("omega", "phase"):
            if k in d:
                kw[k] = _number(f"{where}.{k}", d[k])
        return R.Circle(**kw)
    if kind == "waypoints":
        _check_keys(where, d, _REF_KEYS[kind], {"kind", "times", "points"})
        times = _vector(f"{where}.times", d["times"])
        if not isinstance(d["points"], list):
            raise ConfigError(f"{where}.points: expected an array of [x, y] pairs")
        points = _np.stack([_vector(f"{where}.points[{i}]", p, 2) for i, p in enumerate(d["points"])]) if d["points"] else _np.zeros((0, 2))
        if len(points) != len(times) or len(times) < 1:
            raise ConfigError(f"{where}: times and points must have the same (non-zero) length, got {len(times)} and {len(points)}")
        if _np.any(_np.diff(times) <= 0):
            raise ConfigError(f"{where}.times: must be strictly increasing, got {times.tolist()}")
        return R.Waypoints(times, points)
    _check_keys(where, d, _REF_KEYS[kind], {"kind", "point"})
    return R.SetPoint(_vector(f"{where}.point", d["point"], 2))


def _controller(where: str, d: dict, robot, base_dir: Path):
    from .controllers import KINDS, paper_controller
    from .parameters import theta

    _check_keys(where, d, _CTRL_KEYS, {"kind"})
    kind = d["kind"]
    if kind not in KINDS:
        raise ConfigError(f"{where}.kind: unknown controller {kind!r}; allowed: {list(KINDS)}")
    kw: dict[str, Any] = {}
    n, beta = robot.n_vars, robot.structure.n_theta
    for k in ("lam", "ks", "gamma", "eps"):
        if k in d:
            kw[k] = _positive(f"{where}.{k}", _scalar_or_vector(f"{where}.{k}", d[k]))
    if "rho" in d:
        rho = _number(f"{where}.rho", d["rho"])
        if rho < 0:
            raise ConfigError(f"{where}.rho: must be >= 0, got {rho}")
        kw["rho"] = rho
    if "ks" in kw and _np.ndim(kw["ks"]) == 1 and len(kw["ks"]) != n:
        raise ConfigError(f"{where}.ks: expected a scalar or {n} numbers (one per configuration variable)")
    if "theta0" in d and "nominal_robot" in d:
        raise ConfigError(f"{where}: give theta0 or nominal_robot, not both")
    if "theta0" in d:
        th0 = _scalar_or_vector(f"{where}.theta0", d["theta0"])
        if _np.ndim(th0) == 1 and len(th0) != beta:
            raise ConfigError(f"{where}.theta0: expected a scalar or {beta} numbers (Θ₂ of this robot)")
        kw["theta0"] = th0
    if "nominal_robot" in d:
        nom = _resolve_robot(d["nominal_robot"], base_dir, f"{where}.nominal_robot")
        if nom.structure.theta_layout != robot.structure.theta_layout:
            raise ConfigError(f"{where}.nominal_robot: its structure differs from the plant's")
        kw["theta0"] = _np.asarray(theta(nom))
    for k in ("pinv_threshold", "pinv_max_damping"):
        if k in d:
            v = _number(f"{where}.{k}", d[k])
            if v < 0:
                raise ConfigError(f"{where}.{k}: must be >= 0, got {v}")
            kw[k] = v
    if "adaptation_gains" in d:
        kw["adaptation_gains"] = _positive(f"{where}.adaptation_gains", _scalar_or_vector(f"{where}.adaptation_gains", d["adaptation_gains"]))
    if "feedforward" in d:
        if not isinstance(d["feedforward"], bool):
            raise ConfigError(f"{where}.feedforward: expected true or false")
        kw["feedforward"] = d["feedforward"]
    try:
        return paper_controller(kind, robot, **kw)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _points(where: str, pts, robot):
    if not isinstance(pts, list) or not pts:
        raise ConfigError(f"{where}: expected a non-empty array of {{link = i, sigma = s}} tables (link counted from 1)")
    out = []
    for k, p in enumerate(pts):
        w = f"{where}[{k}]"
        if not isinstance(p, dict):
            raise ConfigError(f"{w}: expected a table {{link = i, sigma = s}}")
        _check_keys(w, p, {"link", "sigma"}, {"link", "sigma"})
        link, sigma = p["link"], _number(f"{w}.sigma", p["sigma"])
        if not isinstance(link, int) or not 1 <= link <= robot.structure.n_links:
            raise ConfigError(f"{w}.link: expected an integer from 1 to {robot.structure.n_links}, got {link!r}")
        if not 0.0 <= sigma <= 1.0:
            raise ConfigError(f"{w}.sigma: arc fraction must be in [0, 1], got {sigma}")
        out.append((link - 1, sigma))
    return out


def run_from_dict(data: Mapping[str, Any], source: str = "<run>", base_dir: Path | None = None) -> RunConfig:
    """Validate a parsed run config and build its :class:`RunConfig` (nothing is computed)."""
    import jax.numpy as jnp

    from .disturbances import ENTRIES, StepForce
    from .simulation import SOLVERS, Scenario, SolverConfig
    from .subtasks import JointLimits, ObstacleAvoidance

    base_dir = base_dir or Path(".")
    src = str(source)
    _check_keys(src, data, _RUN_KEYS, {"robot", "horizon", "q0", "reference", "controller"})
    robot = _resolve_robot(data["robot"], base_dir, f"{src}: robot")
    n = robot.n_vars
    horizon = _number(f"{src}: horizon", data["horizon"])
    if horizon <= 0:
        raise ConfigError(f"{src}: horizon: must be > 0, got {horizon}")
    q0 = _vector(f"{src}: q0", data["q0"], n)
    qd0 = _vector(f"{src}: qd0", data.get("qd0", [0.0] * n), n)
    for sec in ("reference", "controller"):
        if not isinstance(data[sec], dict):
            raise ConfigError(f"{src}: [{sec}] must be a table")
    reference = _reference(f"{src}: reference", data["reference"])
    controller = _controller(f"{src}: controller", data["controller"], robot, base_dir)

    disturbance = None
    if "disturbance" in data:
        d = data["disturbance"]
        w = f"{src}: disturbance"
        _check_keys(w, d, {"kind", "force", "onset", "entry"}, {"kind", "force"})
        if d["kind"] != "step":
            raise ConfigError(f"{w}.kind: unknown {d['kind']!r}; allowed: ['step'] (general forces: use the Python API, ForceFunction)")
        entry = d.get("entry", "physical")
        if entry not in ENTRIES:
            raise ConfigError(f"{w}.entry: unknown {entry!r}; allowed: {list(ENTRIES)}")
        disturbance = StepForce(_vector(f"{w}.force", d["force"], 2), _number(f"{w}.onset", d.get("onset", 0.0)), entry=entry)

    subtasks, obstacles, limits = [], None, None
    if "obstacles" in data:
        d = data["obstacles"]
        w = f"{src}: obstacles"
        _check_keys(w, d, {"centers", "r", "R", "points", "subtask", "weight", "softening"}, {"centers", "r", "R", "points"})
        if not isinstance(d["centers"], list) or not d["centers"]:
            raise ConfigError(f"{w}.centers: expected an array of [x, y] pairs")
        centers = _np.stack([_vector(f"{w}.centers[{i}]", c, 2) for i, c in enumerate(d["centers"])])
        r = _np.broadcast_to(_scalar_or_vector(f"{w}.r", d["r"]), (len(centers),))
        R = _np.broadcast_to(_scalar_or_vector(f"{w}.R", d["R"]), (len(centers),))
        if _np.any(r <= 0) or _np.any(R <= r):
            raise ConfigError(f"{w}: need 0 < r < R for every obstacle, got r = {r.tolist()}, R = {R.tolist()}")
        weight = _positive(f"{w}.weight", _number(f"{w}.weight", d.get("weight", 1.0)))
        soft = _positive(f"{w}.softening", _number(f"{w}.softening", d.get("softening", 1e-4)))
        obstacles = ObstacleAvoidance(centers, r, R, _points(f"{w}.points", d["points"], robot), weight=weight, softening=soft)
        if not isinstance(d.get("subtask", False), bool):
            raise ConfigError(f"{w}.subtask: expected true or false")
        if d.get("subtask", False):
            subtasks.append(obstacles)
    if "joint_limits" in data:
        d = data["joint_limits"]
        w = f"{src}: joint_limits"
        _check_keys(w, d, {"q_min", "q_max", "subtask", "weight", "softening"}, {"q_min", "q_max"})
        qmin = _vector(f"{w}.q_min", d["q_min"], n)  # "-inf" / "inf": that variable is not limited
        qmax = _vector(f"{w}.q_max", d["q_max"], n)
        if _np.any(qmax <= qmin):
            raise ConfigError(f"{w}: need q_min < q_max, got q_min = {qmin.tolist()}, q_max = {qmax.tolist()}")
        weight = _positive(f"{w}.weight", _number(f"{w}.weight", d.get("weight", 1.0)))
        soft = _positive(f"{w}.softening", _number(f"{w}.softening", d.get("softening", 1e-4)))
        limits = JointLimits(qmin, qmax, weight=weight, softening=soft)
        if not isinstance(d.get("subtask", False), bool):
            raise ConfigError(f"{w}.subtask: expected true or false")
        if d.get("subtask", False):
            subtasks.append(limits)

    solver_kw = dict(data.get("solver", {}))
    _check_keys(f"{src}: solver", solver_kw, _SOLVER_KEYS)
    if "solver" in solver_kw and solver_kw["solver"] not in SOLVERS:
        raise ConfigError(f"{src}: solver.solver: unknown {solver_kw['solver']!r}; allowed: {list(SOLVERS)}")
    try:
        solver = SolverConfig(**solver_kw)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{src}: solver: {exc}") from None

    f = lambda x: jnp.asarray(_np.asarray(x, dtype=float))  # noqa: E731
    scenario = Scenario(
        plant=robot, controller=controller, reference=reference, q0=f(q0), qd0=f(qd0), t1=f(horizon),
        subtasks=tuple(subtasks), disturbance=disturbance, obstacles=obstacles, limits=limits,
    )
    return RunConfig(data.get("name", Path(src).stem), scenario, solver, src)


def load_run(path: str | Path) -> RunConfig:
    """Read and validate a run config file (``configs/paper/*.toml``)."""
    path = Path(path)
    return run_from_dict(read_run_toml(path), str(path), path.parent)


# ---------------------------------------------------------------------------------------------
# Sweep configurations (nominal run + controllers + uncertainty)
# ---------------------------------------------------------------------------------------------

_SWEEP_KEYS = {"name", "description", "run", "samples", "chunk", "seed", "layout", "controllers", "uncertainty"}
_UNC_KEYS = {"default", "params", "q0", "disturbance", "obstacles"}


class SweepConfig:
    """A validated sweep: the nominal ``run``, the ``controllers`` to compare, the ``model``."""

    def __init__(self, name, run, controllers, model, samples, chunk, seed, source, raw, layout="auto"):
        self.name, self.run, self.controllers, self.model = name, run, controllers, model
        self.samples, self.chunk, self.seed, self.source, self.raw = samples, chunk, seed, source, raw
        self.layout = layout  # batch_metrics' layout: "auto", "vmap" or "lanes"


def _int(where, v, minimum):
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ConfigError(f"{where}: expected an integer >= {minimum}, got {v!r}")
    return v


def uncertainty_from_dict(d: Mapping[str, Any], robot, where: str = "uncertainty"):
    """Build the :class:`~hyriso_jax.uncertainty.UncertaintyModel` of an ``[uncertainty]`` table."""
    from .uncertainty import UncertaintyError, make_uncertainty

    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a table")
    _check_keys(where, d, _UNC_KEYS)
    for key in ("params", "q0", "disturbance", "obstacles"):
        if key in d and not isinstance(d[key], dict):
            raise ConfigError(f"{where}.{key}: expected a table")
    if "params" in d:
        for name, spec in d["params"].items():
            if not isinstance(spec, dict):
                raise ConfigError(f"{where}.params.{name}: expected a table like {{ dist = \"uniform_rel\", rel = 0.2 }}")
    kw: dict[str, Any] = {}
    if "q0" in d:
        _check_keys(f"{where}.q0", d["q0"], {"halfwidth"}, {"halfwidth"})
        kw["q0_halfwidth"] = _scalar_or_vector(f"{where}.q0.halfwidth", d["q0"]["halfwidth"])
    if "disturbance" in d:
        dd = d["disturbance"]
        _check_keys(f"{where}.disturbance", dd, {"magnitude_rel", "angle", "onset"})
        for key, arg in (("magnitude_rel", "force_rel"), ("angle", "force_angle"), ("onset", "onset_halfwidth")):
            if key in dd:
                kw[arg] = _number(f"{where}.disturbance.{key}", dd[key])
    if "obstacles" in d:
        _check_keys(f"{where}.obstacles", d["obstacles"], {"halfwidth"}, {"halfwidth"})
        kw["obstacle_halfwidth"] = _number(f"{where}.obstacles.halfwidth", d["obstacles"]["halfwidth"])
    if "q0_halfwidth" in kw and _np.ndim(kw["q0_halfwidth"]) == 1 and len(kw["q0_halfwidth"]) != robot.n_vars:
        raise ConfigError(f"{where}.q0.halfwidth: expected a number or {robot.n_vars} numbers")
    try:
        return make_uncertainty(robot, params=d.get("params", {}), default=d.get("default"), **kw)
    except (UncertaintyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def load_sweep(path: str | Path, samples: int | None = None, chunk: int | None = None, seed: int | None = None,
               layout: str | None = None) -> SweepConfig:
    """Read and validate a sweep config (``configs/sweeps/*.toml``); CLI overrides win."""
    path = Path(path)
    data = read_toml(path)
    src = str(path)
    if "controller" in data or ("base" in data and "controllers" not in data):
        # a run config with a [sweep] table (e.g. `hyriso tune`'s best_gains.toml): sweep its controller
        data_run = read_run_toml(path)
        if "sweep" not in data_run or not isinstance(data_run["sweep"], dict):
            raise ConfigError(f"{src}: a run config can be swept only with a [sweep] table "
                              "(samples, chunk, seed, [sweep.uncertainty]); or write a sweep config")
        sw = data_run.pop("sweep")
        _check_keys(f"{src}: sweep", sw, {"samples", "chunk", "seed", "layout", "uncertainty", "description"}, {"uncertainty"})
        run = run_from_dict(data_run, src, path.parent)
        name = data_run.get("name", path.stem)
        data = dict(sw, name=name, run=src)
        # keyed by the controller kind, so that sweeps of two gain files of one structure (say the
        # tuner's initial and tuned gains) share one compiled program
        controllers = {run.scenario.controller.kind: run.scenario.controller}
        robot = run.scenario.plant
    else:
        _check_keys(src, data, _SWEEP_KEYS, {"run", "controllers", "uncertainty"})
        run = load_run(path.parent / data["run"]) if (path.parent / data["run"]).is_file() else load_run(data["run"])
        robot = run.scenario.plant
        if not isinstance(data["controllers"], dict) or not data["controllers"]:
            raise ConfigError(f"{src}: controllers: expected one or more tables [controllers.NAME]")
        controllers = {name: _controller(f"{src}: controllers.{name}", tbl, robot, path.parent)
                       for name, tbl in data["controllers"].items()}
    model = uncertainty_from_dict(data["uncertainty"], robot, f"{src}: uncertainty")
    samples = _int(f"{src}: samples", samples if samples is not None else data.get("samples", 1000), 1)
    chunk = _int(f"{src}: chunk", chunk if chunk is not None else data.get("chunk", 64), 1)
    seed = _int(f"{src}: seed", seed if seed is not None else data.get("seed", 0), 0)
    if seed >= 2**32:
        raise ConfigError(f"{src}: seed: must be below 2**32, got {seed}")
    from .batch import LAYOUTS

    layout = layout if layout is not None else data.get("layout", "auto")
    if layout not in LAYOUTS:
        raise ConfigError(f"{src}: layout: expected one of {list(LAYOUTS)}, got {layout!r}")
    raw = dict(data, samples=samples, chunk=chunk, seed=seed, layout=layout, run=str(run.source))
    return SweepConfig(data.get("name", path.stem), run, controllers, model, samples, chunk, seed, src, raw, layout)


# ---------------------------------------------------------------------------------------------
# Tuning configurations (run + tunable gains + objective + optimiser + uncertainty)
# ---------------------------------------------------------------------------------------------

_TUNE_KEYS = {"name", "description", "run", "horizon", "samples", "seed", "eval_samples", "eval_seed", "gains",
              "objective", "optimizer", "solver", "uncertainty"}
_GAIN_KEYS = {"shape", "low", "high"}
_OBJ_KEYS = {"transient", "w_error", "w_effort", "w_collision", "margin", "w_failure"}
_OPT_KEYS = {"steps", "learning_rate", "schedule", "warmup", "clip", "patience", "min_delta", "checkpoint_every",
             "max_bad_steps"}
_TUNE_SOLVER_KEYS = {"solver", "max_steps", "checkpoints"}


def load_tune(path: str | Path):
    """Read and validate a tuning config (``configs/tuning/*.toml``) into a
    :class:`~hyriso_jax.tune.TuneConfig` (nothing is computed)."""
    import dataclasses

    from .runner import with_horizon
    from .tune import GainSpec, OptimizerConfig, TuneConfig, TuneError, make_objective, make_problem

    path = Path(path)
    data = read_toml(path)
    src = str(path)
    _check_keys(src, data, _TUNE_KEYS, {"run", "gains"})
    run_path = path.parent / data["run"] if (path.parent / data["run"]).is_file() else Path(data["run"])
    run = load_run(run_path)
    horizon = None
    if "horizon" in data:
        horizon = _number(f"{src}: horizon", data["horizon"])
        if horizon <= 0:
            raise ConfigError(f"{src}: horizon: must be > 0, got {horizon}")
        run = with_horizon(run, horizon)
    for sec in ("gains", "objective", "optimizer", "solver", "uncertainty"):
        if sec in data and not isinstance(data[sec], dict):
            raise ConfigError(f"{src}: [{sec}] must be a table")
    try:
        specs = []
        for name, spec in data["gains"].items():
            if not isinstance(spec, dict):
                raise ConfigError(f"{src}: gains.{name}: expected a table like {{ shape = \"scalar\", low = 1.0, high = 50.0 }}")
            _check_keys(f"{src}: gains.{name}", spec, _GAIN_KEYS)
            kw = {k: (spec[k] if k == "shape" else _number(f"{src}: gains.{name}.{k}", spec[k])) for k in spec}
            specs.append(GainSpec(name, **kw))
        obj = dict(data.get("objective", {}))
        _check_keys(f"{src}: objective", obj, _OBJ_KEYS)
        objective = make_objective(**{k: _number(f"{src}: objective.{k}", v) for k, v in obj.items()})
        opt = dict(data.get("optimizer", {}))
        _check_keys(f"{src}: optimizer", opt, _OPT_KEYS)
        optimizer = OptimizerConfig(**opt)
        sol = dict(data.get("solver", {}))
        _check_keys(f"{src}: solver", sol, _TUNE_SOLVER_KEYS)
        solver = dataclasses.replace(run.solver, **sol)
        unc = data.get("uncertainty", {"default": {"dist": "fixed"}})
        model = uncertainty_from_dict(unc, run.scenario.plant, f"{src}: uncertainty")
        samples = _int(f"{src}: samples", data.get("samples", 16), 1)
        eval_samples = _int(f"{src}: eval_samples", data.get("eval_samples", 64), 1)
        seed = _int(f"{src}: seed", data.get("seed", 0), 0)
        eval_seed = _int(f"{src}: eval_seed", data.get("eval_seed", seed + 1), 0)
        for k, v in (("seed", seed), ("eval_seed", eval_seed)):
            if v >= 2**32:
                raise ConfigError(f"{src}: {k}: must be below 2**32, got {v}")
        problem = make_problem(run.scenario, model, objective, specs, seed, solver)
    except (TuneError, ValueError, TypeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{src}: {exc}") from None
    return TuneConfig(name=data.get("name", path.stem), problem=problem, optimizer=optimizer, samples=samples,
                      eval_samples=eval_samples, eval_seed=eval_seed, run_path=str(run_path), horizon=horizon,
                      raw=data, source=src, uncertainty_raw=unc)
