"""TOML → validated library objects: the schema and its validation (the files themselves are
read by :mod:`hyriso_jax.toml_io`).  The only module that knows the configs' kind strings.

Every error is a :class:`ConfigError` that names the file, the field and what is allowed, and is
raised before anything is computed.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import diffrax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import references as R
from .batch import LAYOUTS
from .builtin_robots import CONFIG_KINDS, configs_dir
from .controllers import AdaptiveController, ExactController, NominalController, RobustController
from .disturbances import ENTRIES, StepForce
from .parameters import theta
from .plant import loop_model
from .robot import BUILTIN_ROBOTS, LinkSpec, Robot, RobotError, builtin_robot, make_robot
from .runner import RunConfig, with_horizon
from .simulation import Scenario, SolverConfig
from .solvers import ESDIRK5, Adams, Rodas4, Tsit5
from .spatial_robot import SpatialLinkSpec, SpatialRobot, make_spatial_robot, spatial_2r2s_robot
from .subtasks import JointCentring, JointLimits, ObstacleAvoidance
from .sweep import MAX_SAMPLES, SweepConfig
from .toml_io import ConfigError, read_run_toml, read_toml, write_toml
from .tune import GainSpec, OptimizerConfig, TuneConfig, TuneError, TuningScenario, make_objective, make_problem
from .uncertainty import UncertaintyError, make_uncertainty


def packaged_config(path_or_name: str | Path) -> Path:
    """``path_or_name`` if it is a file; else the shipped config it names, so that the
    documented paths work from any folder with an installed wheel: ``configs/paper/circle_adaptive.toml``,
    ``paper/circle_adaptive.toml`` or ``paper/circle_adaptive`` all give
    ``hyriso_jax/configs/paper/circle_adaptive.toml`` (kinds: ``CONFIG_KINDS``: paper, robots, sweeps, tuning, fig1, extended, spatial).
    Anything else is returned unchanged (and read_toml reports the missing file)."""
    path = Path(path_or_name)
    if path.is_file() or path.is_absolute():
        return path
    parts = path.parts[1:] if path.parts[:1] == ("configs",) else path.parts
    if len(parts) == 2 and parts[0] in CONFIG_KINDS:
        cand = configs_dir() / parts[0] / (parts[1] if parts[1].endswith(".toml") else parts[1] + ".toml")
        if cand.is_file():
            return cand
    return path


def _check_keys(where: str, table: Mapping[str, Any], allowed: set[str], required: set[str] = frozenset()):
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {missing}")


_LINK_KEYS = {f.name for f in LinkSpec.__dataclass_fields__.values()}
_SPATIAL_LINK_KEYS = {f.name for f in SpatialLinkSpec.__dataclass_fields__.values()}
_ROBOT_KEYS = {"name", "description", "links", "groups", "shared", "end_effector_mass", "gravity", "space"}
SPACES = ("planar", "spatial")  # a robot file's ``space``: the planar model, or the spatial one


def robot_from_dict(data: Mapping[str, Any], source: str = "<robot>") -> Robot | SpatialRobot:
    """Build a robot from a parsed TOML table (see ``configs/robots/*.toml`` for the format):
    a planar :class:`~hyriso_jax.robot.Robot`, or with ``space = "spatial"`` a
    :class:`~hyriso_jax.spatial_robot.SpatialRobot`.

    ``source`` names the file in error messages.
    """
    space = data.get("space", "planar")
    if space not in SPACES:
        raise ConfigError(f"{source}: space: unknown {space!r}; allowed: {list(SPACES)}")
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
        if space == "spatial":
            _check_keys(where, ln, _SPATIAL_LINK_KEYS, {"kind", "joint", "length", "mass"})
            links.append(SpatialLinkSpec(**ln))
        else:
            _check_keys(where, ln, _LINK_KEYS, {"kind", "joint", "length", "mass"})
            links.append(LinkSpec(**ln))
    groups = data["groups"]
    if not isinstance(groups, dict):
        raise ConfigError(f"{source}: groups: expected a table of group name = gain")
    if space == "spatial":
        try:
            return make_spatial_robot(links, groups, end_effector_mass=data.get("end_effector_mass"),
                                      shared=data.get("shared", {}), gravity=data.get("gravity", (0.0, 0.0, 0.0)),
                                      name=data.get("name", Path(source).stem))
        except RobotError as exc:
            raise ConfigError(f"{source}: {exc}") from None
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


def load_robot(path_or_name: str | Path) -> Robot | SpatialRobot:
    """A robot from a TOML file, or a built-in by name (one of ``BUILTIN_ROBOTS``).  A robot file
    may name a ``base = "other.toml"`` (relative to it) and override its keys, as run configs do;
    ``space = "spatial"`` makes it a spatial robot."""
    if isinstance(path_or_name, str) and path_or_name in BUILTIN_ROBOTS:
        return builtin_robot(path_or_name)
    path = packaged_config(path_or_name)
    return robot_from_dict(read_run_toml(path), str(path))


# ---------------------------------------------------------------------------------------------
# Run configurations (scenario + solver)
# ---------------------------------------------------------------------------------------------


def _number(where: str, value) -> float:
    """A number, or a string arithmetic expression in numbers and ``pi`` (e.g. ``"-pi/16"``)."""
    if isinstance(value, bool):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        try:
            node = ast.parse(value, mode="eval").body
            return float(_eval_expr(node))
        except (SyntaxError, ValueError, ZeroDivisionError):
            pass
    raise ConfigError(f"{where}: expected a number or an expression in numbers and pi (e.g. \"-pi/16\"), got {value!r}")


def _eval_expr(node):
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return node.value
    if isinstance(node, ast.Name) and node.id in ("pi", "inf"):
        return math.pi if node.id == "pi" else math.inf
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _eval_expr(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)):
        a, b = _eval_expr(node.left), _eval_expr(node.right)
        return {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b, ast.Div: a / b if b else math.nan, ast.Pow: a**b}[type(node.op)]
    raise ValueError("unsupported expression")


def _vector(where: str, value, n: int | None = None) -> np.ndarray:
    if not isinstance(value, list):
        raise ConfigError(f"{where}: expected an array of numbers, got {value!r}")
    out = np.array([_number(f"{where}[{i}]", v) for i, v in enumerate(value)])
    if n is not None and out.shape != (n,):
        raise ConfigError(f"{where}: expected {n} numbers, got {len(value)}")
    return out


def _scalar_or_vector(where: str, value):
    return _vector(where, value) if isinstance(value, list) else _number(where, value)


def _finite(where: str, x):
    arr = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: must be finite, got {arr.tolist()}")
    return x


def _positive(where: str, x):
    arr = np.asarray(_finite(where, x), dtype=float)
    if np.any(arr <= 0):
        raise ConfigError(f"{where}: must be > 0, got {arr.tolist()}")
    return x


_RUN_KEYS = {"name", "description", "robot", "horizon", "q0", "qd0", "reference", "controller", "disturbance",
             "obstacles", "joint_limits", "joint_centring", "solver", "sweep"}  # [sweep]: used by load_sweep only
# the references of each task dimension (the paper's are planar, the helix spatial)
_REF_DIMS = {"circle": 2, "paper_circle": 2, "paper_lines": 2, "helix": 3, "waypoints": None, "setpoint": None}
_REF_KEYS = {"circle": {"kind", "center", "radii", "omega", "phase"},
             "helix": {"kind", "center", "radius", "omega", "rise", "phase"},
             "waypoints": {"kind", "times", "points"},
             "setpoint": {"kind", "point"},
             "paper_circle": {"kind"}, "paper_lines": {"kind"}}
_CTRL_KEYS = {"kind", "lam", "ks", "gamma", "rho", "eps", "theta0", "nominal_robot", "feedforward",
              "pinv_threshold", "pinv_max_damping", "adaptation_gains"}
_SOLVER_KEYS = {"solver", "rtol", "atol", "max_steps", "n_save", "dt0", "sigma_stop", "qd_stop", "checkpoints"}


_SPATIAL_BUILTINS = {"spatial_2R2S": spatial_2r2s_robot}


def _resolve_robot(spec, base_dir: Path, where: str):
    if spec in BUILTIN_ROBOTS:
        return builtin_robot(spec)
    if spec in _SPATIAL_BUILTINS:
        return _SPATIAL_BUILTINS[spec]()
    for cand in (base_dir / spec, Path(spec)):
        if cand.is_file():
            return robot_from_dict(read_run_toml(cand), str(cand))
    raise ConfigError(f"{where}: {spec!r} is neither a built-in robot ({sorted([*BUILTIN_ROBOTS, *_SPATIAL_BUILTINS])}) "
                      "nor a robot TOML file")


def task_dim(robot) -> int:
    """d, the dimension of ``robot``'s task space (2 planar, 3 spatial): the length of every
    point, centre and force in a run config for it."""
    return loop_model(robot).task_dim


def _reference(where: str, d: dict, dim: int = 2):
    kind = d.get("kind")
    if kind not in _REF_KEYS:
        raise ConfigError(f"{where}.kind: unknown reference {kind!r}; allowed: {sorted(_REF_KEYS)}")
    if _REF_DIMS[kind] not in (None, dim):
        allowed = sorted(k for k, v in _REF_DIMS.items() if v in (None, dim))
        raise ConfigError(f"{where}.kind: {kind!r} is a {_REF_DIMS[kind]}D reference and this robot's task space is "
                          f"{dim}D; allowed: {allowed}")
    _check_keys(where, d, _REF_KEYS[kind])
    if kind == "paper_circle":
        return R.paper_circle()
    if kind == "paper_lines":
        return R.paper_lines()
    if kind == "circle":
        kw = {}
        if "center" in d:
            kw["center"] = _finite(f"{where}.center", _vector(f"{where}.center", d["center"], 2))
        if "radii" in d:
            kw["radii"] = _finite(f"{where}.radii", _vector(f"{where}.radii", d["radii"], 2))
        for k in ("omega", "phase"):
            if k in d:
                kw[k] = _finite(f"{where}.{k}", _number(f"{where}.{k}", d[k]))
        return _build(where, R.Circle, **kw)
    if kind == "helix":
        _check_keys(where, d, _REF_KEYS[kind], {"kind", "center", "radius", "omega"})
        kw = {"center": _finite(f"{where}.center", _vector(f"{where}.center", d["center"], 3))}
        for k in ("radius", "omega", "rise", "phase"):
            if k in d:
                kw[k] = _finite(f"{where}.{k}", _number(f"{where}.{k}", d[k]))
        return _build(where, R.Helix, **kw)
    if kind == "waypoints":
        _check_keys(where, d, _REF_KEYS[kind], {"kind", "times", "points"})
        times = _finite(f"{where}.times", _vector(f"{where}.times", d["times"]))
        if not isinstance(d["points"], list):
            raise ConfigError(f"{where}.points: expected an array of points ({dim} numbers each)")
        points = np.stack([_finite(f"{where}.points[{i}]", _vector(f"{where}.points[{i}]", p, dim))
                           for i, p in enumerate(d["points"])]) if d["points"] else np.zeros((0, dim))
        if len(points) != len(times) or len(times) < 1:
            raise ConfigError(f"{where}: times and points must have the same (non-zero) length, got {len(times)} and {len(points)}")
        if np.any(np.diff(times) <= 0):
            raise ConfigError(f"{where}.times: must be strictly increasing, got {times.tolist()}")
        return _build(where, R.Waypoints, times, points)
    _check_keys(where, d, _REF_KEYS[kind], {"kind", "point"})
    return _build(where, R.SetPoint, _finite(f"{where}.point", _vector(f"{where}.point", d["point"], dim)))


def _build(where: str, cls, *args, **kw):
    """``cls(*args, **kw)``, its ValueError as a ConfigError naming the file (``where``)."""
    try:
        return cls(*args, **kw)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


# controller kind -> (class, the gains it takes); the paper's configs list every gain of Sec. V-A
# in each controller table, so a gain of another built-in law is accepted (and validated) unused
CONTROLLERS = {
    "adaptive": (AdaptiveController, {"lam", "ks", "gamma", "theta0", "adaptation_gains"}),
    "robust": (RobustController, {"lam", "ks", "rho", "eps", "theta0"}),
    "exact": (ExactController, {"lam", "ks", "theta0"}),
    "nominal": (NominalController, {"lam", "ks", "theta0"}),
}
_CONTROLLER_KINDS = {cls: kind for kind, (cls, _) in CONTROLLERS.items()}


def controller_kind(ctrl) -> str:
    """The TOML ``kind`` of a built-in controller (a ConfigError for any other class)."""
    try:
        return _CONTROLLER_KINDS[type(ctrl)]
    except KeyError:
        raise ConfigError(f"controller: {type(ctrl).__name__} has no TOML kind; allowed: "
                          f"{sorted(CONTROLLERS)} (write user-defined controllers in Python)") from None


def _controller(where: str, d: dict, robot, base_dir: Path):
    _check_keys(where, d, _CTRL_KEYS, {"kind"})
    kind = d["kind"]
    if kind not in CONTROLLERS:
        raise ConfigError(f"{where}.kind: unknown controller {kind!r}; allowed: {list(CONTROLLERS)}")
    cls, takes = CONTROLLERS[kind]
    kw: dict[str, Any] = {}
    n, beta = robot.n_vars, robot.structure.n_theta
    for k in ("lam", "ks", "gamma", "eps"):
        if k in d:
            kw[k] = _positive(f"{where}.{k}", _scalar_or_vector(f"{where}.{k}", d[k]))
    if "rho" in d:
        rho = _number(f"{where}.rho", d["rho"])
        if not rho >= 0 or not math.isfinite(rho):
            raise ConfigError(f"{where}.rho: expected a finite number >= 0, got {rho}")
        kw["rho"] = rho
    if "ks" in kw and np.ndim(kw["ks"]) == 1 and len(kw["ks"]) != n:
        raise ConfigError(f"{where}.ks: expected a scalar or {n} numbers (one per configuration variable)")
    if "theta0" in d and "nominal_robot" in d:
        raise ConfigError(f"{where}: give theta0 or nominal_robot, not both")
    if "theta0" in d:
        th0 = _scalar_or_vector(f"{where}.theta0", d["theta0"])
        if np.ndim(th0) == 1 and len(th0) != beta:
            raise ConfigError(f"{where}.theta0: expected a scalar or {beta} numbers (Θ₂ of this robot)")
        kw["theta0"] = th0
    if "nominal_robot" in d:
        nom = _resolve_robot(d["nominal_robot"], base_dir, f"{where}.nominal_robot")
        if nom.structure.theta_layout != robot.structure.theta_layout:
            raise ConfigError(f"{where}.nominal_robot: its structure differs from the plant's")
        kw["theta0"] = np.asarray(theta(nom))
    for k in ("pinv_threshold", "pinv_max_damping"):
        if k in d:
            v = _number(f"{where}.{k}", d[k])
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigError(f"{where}.{k}: expected a finite number >= 0, got {v}")
            kw[k] = v
    if "adaptation_gains" in d:
        kw["adaptation_gains"] = _positive(f"{where}.adaptation_gains", _scalar_or_vector(f"{where}.adaptation_gains", d["adaptation_gains"]))
    if "feedforward" in d:
        if not isinstance(d["feedforward"], bool):
            raise ConfigError(f"{where}.feedforward: expected true or false")
        kw["feedforward"] = d["feedforward"]
    for k in ("gamma", "rho", "eps", "adaptation_gains"):
        if k in kw and k not in takes:
            if k == "adaptation_gains":
                raise ConfigError(f"{where}.adaptation_gains: only the adaptive controller has adaptation gains")
            del kw[k]  # a gain of another law (the paper's configs list them all)
    try:
        return cls(robot, **kw)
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


# solver name -> a function of (rtol, atol) building it; "auto" leaves the choice to each controller
SOLVERS = {
    "auto": None,
    "tsit5": lambda rtol, atol: Tsit5(),
    "adams": lambda rtol, atol: Adams(),
    "diffrax_tsit5": lambda rtol, atol: diffrax.Tsit5(),
    "dopri5": lambda rtol, atol: diffrax.Dopri5(),
    "dopri8": lambda rtol, atol: diffrax.Dopri8(),
    "bosh3": lambda rtol, atol: diffrax.Bosh3(),
    "rodas4": lambda rtol, atol: Rodas4(),
    "esdirk5": lambda rtol, atol: ESDIRK5(rtol=rtol, atol=atol),
    "kvaerno5": lambda rtol, atol: diffrax.Kvaerno5(root_finder=optx.Newton(rtol=rtol, atol=atol)),
    "kvaerno3": lambda rtol, atol: diffrax.Kvaerno3(root_finder=optx.Newton(rtol=rtol, atol=atol)),
}


def solver_config(name: str = "auto", **settings) -> SolverConfig:
    """A :class:`~hyriso_jax.simulation.SolverConfig` with the solver named ``name`` (one of
    ``SOLVERS``) built at the given tolerances; ``settings`` are the other fields."""
    if name not in SOLVERS:
        raise ConfigError(f"solver: unknown {name!r}; allowed: {list(SOLVERS)}")
    try:
        base = SolverConfig(**settings)
        make = SOLVERS[name]
        tol = base.tolerances()  # the default float dtype's, which the loaded arrays have
        return SolverConfig(**{**settings, "solver": None if make is None else make(*tol)})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"solver: {exc}") from None


def solver_from_dict(d: Mapping[str, Any], where: str = "solver") -> SolverConfig:
    """The ``[solver]`` table of a run config."""
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a table")
    _check_keys(where, d, _SOLVER_KEYS)
    kw = dict(d)
    name = kw.pop("solver", "auto")
    if name not in SOLVERS:
        raise ConfigError(f"{where}.solver: unknown {name!r}; allowed: {list(SOLVERS)}")
    for k in ("rtol", "atol", "dt0", "sigma_stop", "qd_stop"):
        if k in kw and kw[k] is not None:
            kw[k] = _number(f"{where}.{k}", kw[k])
    try:
        return solver_config(name, **kw)
    except ConfigError as exc:
        msg = str(exc).removeprefix("solver: ")
        if msg.startswith("solver.") and where.endswith("solver"):  # it names the field already
            raise ConfigError(f"{where.removesuffix('solver')}{msg}") from None
        raise ConfigError(f"{where}: {msg}") from None


def run_from_dict(data: Mapping[str, Any], source: str = "<run>", base_dir: Path | None = None) -> RunConfig:
    """Validate a parsed run config and build its :class:`RunConfig` (nothing is computed)."""
    base_dir = base_dir or Path(".")
    src = str(source)
    _check_keys(src, data, _RUN_KEYS, {"robot", "horizon", "q0", "reference", "controller"})
    robot = _resolve_robot(data["robot"], base_dir, f"{src}: robot")
    n = robot.n_vars
    horizon = _number(f"{src}: horizon", data["horizon"])
    if not (horizon > 0 and math.isfinite(horizon)):
        raise ConfigError(f"{src}: horizon: expected a finite number > 0, got {horizon}")
    q0 = _finite(f"{src}: q0", _vector(f"{src}: q0", data["q0"], n))
    qd0 = _finite(f"{src}: qd0", _vector(f"{src}: qd0", data.get("qd0", [0.0] * n), n))
    for sec in ("reference", "controller"):
        if not isinstance(data[sec], dict):
            raise ConfigError(f"{src}: [{sec}] must be a table")
    dim = task_dim(robot)
    reference = _reference(f"{src}: reference", data["reference"], dim)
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
        force = _finite(f"{w}.force", _vector(f"{w}.force", d["force"], dim))
        onset = _finite(f"{w}.onset", _number(f"{w}.onset", d.get("onset", 0.0)))
        disturbance = _build(w, StepForce, force, onset, entry=entry)

    subtasks, obstacles, limits = [], None, None
    if "obstacles" in data:
        d = data["obstacles"]
        w = f"{src}: obstacles"
        _check_keys(w, d, {"centers", "r", "R", "points", "subtask", "weight", "softening"}, {"centers", "r", "R", "points"})
        if not isinstance(d["centers"], list) or not d["centers"]:
            raise ConfigError(f"{w}.centers: expected an array of points ({dim} numbers each)")
        centers = np.stack([_finite(f"{w}.centers[{i}]", _vector(f"{w}.centers[{i}]", c, dim)) for i, c in enumerate(d["centers"])])
        r, R = (_finite(f"{w}.{k}", _scalar_or_vector(f"{w}.{k}", d[k])) for k in ("r", "R"))
        for k, v in (("r", r), ("R", R)):
            if np.ndim(v) == 1 and len(v) != len(centers):
                raise ConfigError(f"{w}.{k}: expected a number or {len(centers)} numbers (one per obstacle), got {len(v)}")
        r = np.broadcast_to(r, (len(centers),))
        R = np.broadcast_to(R, (len(centers),))
        if np.any(r <= 0) or np.any(R <= r):
            raise ConfigError(f"{w}: need 0 < r < R for every obstacle, got r = {r.tolist()}, R = {R.tolist()}")
        weight = _positive(f"{w}.weight", _number(f"{w}.weight", d.get("weight", 1.0)))
        soft = _positive(f"{w}.softening", _number(f"{w}.softening", d.get("softening", 1e-4)))
        obstacles = _build(w, ObstacleAvoidance, centers, r, R, _points(f"{w}.points", d["points"], robot), weight=weight,
                           softening=soft)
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
        for k, v in (("q_min", qmin), ("q_max", qmax)):
            if np.any(np.isnan(v)):
                raise ConfigError(f"{w}.{k}: must be numbers (-inf / inf: not limited), got {v.tolist()}")
        if np.any(qmin == np.inf) or np.any(qmax == -np.inf):
            raise ConfigError(f"{w}: q_min = inf or q_max = -inf limits nothing; write q_min = -inf, q_max = inf for "
                              f"no limit, got q_min = {qmin.tolist()}, q_max = {qmax.tolist()}")
        if np.any(qmax <= qmin):
            raise ConfigError(f"{w}: need q_min < q_max, got q_min = {qmin.tolist()}, q_max = {qmax.tolist()}")
        weight = _positive(f"{w}.weight", _number(f"{w}.weight", d.get("weight", 1.0)))
        soft = _positive(f"{w}.softening", _number(f"{w}.softening", d.get("softening", 1e-4)))
        limits = _build(w, JointLimits, qmin, qmax, weight=weight, softening=soft)
        if not isinstance(d.get("subtask", False), bool):
            raise ConfigError(f"{w}.subtask: expected true or false")
        if d.get("subtask", False):
            subtasks.append(limits)
    if "joint_centring" in data:  # only ever a subtask: it monitors nothing
        d = data["joint_centring"]
        w = f"{src}: joint_centring"
        if not isinstance(d, dict):
            raise ConfigError(f"{w}: expected a table [joint_centring] with weight (and center)")
        _check_keys(w, d, {"weight", "center"}, {"weight"})
        weight = _finite(f"{w}.weight", _number(f"{w}.weight", d["weight"]))
        if weight < 0:
            raise ConfigError(f"{w}.weight: must be >= 0 (0: ψ = 0), got {weight}")
        center = _finite(f"{w}.center", _vector(f"{w}.center", d["center"], n)) if "center" in d else q0
        subtasks.append(_build(w, JointCentring, center, weight))

    solver = solver_from_dict(data.get("solver", {}), f"{src}: solver")

    f = lambda x: jnp.asarray(np.asarray(x, dtype=float))  # noqa: E731
    scenario = Scenario(
        plant=robot, controller=controller, reference=reference, q0=f(q0), qd0=f(qd0), t1=f(horizon),
        subtasks=tuple(subtasks), disturbance=disturbance, obstacles=obstacles, limits=limits,
    )
    return RunConfig(data.get("name", Path(src).stem), scenario, solver, src)


def load_run(path: str | Path) -> RunConfig:
    """Read and validate a run config file (``configs/paper/*.toml``; a shipped one also by
    name, see :func:`packaged_config`)."""
    path = packaged_config(path)
    return run_from_dict(read_run_toml(path), str(path), path.parent)


# ---------------------------------------------------------------------------------------------
# Sweep configurations (nominal run + controllers + uncertainty)
# ---------------------------------------------------------------------------------------------

_SWEEP_KEYS = {"name", "description", "run", "samples", "chunk", "seed", "layout", "controllers", "uncertainty",
               "cluster"}
_CLUSTER_KEYS = {"scheduler", "workers"}


def _cluster(where: str, d) -> dict:
    """A sweep's ``[cluster]`` table: ``scheduler = "ADDRESS"`` or ``workers = N`` (one of them)."""
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a table")
    _check_keys(where, d, _CLUSTER_KEYS)
    if len(d) != 1:
        raise ConfigError(f"{where}: give one of 'scheduler' (an address, e.g. \"tcp://host:8786\") or 'workers' "
                          f"(a number of local worker processes), got {sorted(d) or 'neither'}")
    if "scheduler" in d and not (isinstance(d["scheduler"], str) and d["scheduler"].strip()):
        raise ConfigError(f"{where}.scheduler: expected an address string, got {d['scheduler']!r}")
    if "workers" in d:
        _int(f"{where}.workers", d["workers"], 1, 4096)
    return dict(d)
_UNC_KEYS = {"default", "params", "q0", "disturbance", "obstacles"}


def _int(where, v, minimum, maximum: int | None = None):
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ConfigError(f"{where}: expected an integer >= {minimum}, got {v!r}")
    if maximum is not None and v > maximum:
        raise ConfigError(f"{where}: expected an integer <= {maximum:_}, got {v:_}")
    return v


def uncertainty_from_dict(d: Mapping[str, Any], robot, where: str = "uncertainty"):
    """Build the :class:`~hyriso_jax.uncertainty.UncertaintyModel` of an ``[uncertainty]`` table."""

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
    if "q0_halfwidth" in kw and np.ndim(kw["q0_halfwidth"]) == 1 and len(kw["q0_halfwidth"]) != robot.n_vars:
        raise ConfigError(f"{where}.q0.halfwidth: expected a number or {robot.n_vars} numbers")
    try:
        return make_uncertainty(robot, params=d.get("params", {}), default=d.get("default"), **kw)
    except (UncertaintyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def load_sweep(path: str | Path, samples: int | None = None, chunk: int | None = None, seed: int | None = None,
               layout: str | None = None) -> SweepConfig:
    """Read and validate a sweep config (``configs/sweeps/*.toml``, or a shipped one by name);
    CLI overrides win."""
    path = packaged_config(path)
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
        controllers = {controller_kind(run.scenario.controller): run.scenario.controller}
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
    samples = _int(f"{src}: samples", samples if samples is not None else data.get("samples", 1000), 1, MAX_SAMPLES)
    chunk = _int(f"{src}: chunk", chunk if chunk is not None else data.get("chunk", 64), 1, MAX_SAMPLES)
    seed = _int(f"{src}: seed", seed if seed is not None else data.get("seed", 0), 0)
    if seed >= 2**32:
        raise ConfigError(f"{src}: seed: must be below 2**32, got {seed}")
    layout = layout if layout is not None else data.get("layout", "auto")
    if layout == "lanes":  # the name of the sequential layout before 0.2
        warnings.warn(f"{src}: layout = \"lanes\" is now called \"sequential\"", FutureWarning, stacklevel=2)
        layout = "sequential"
    if layout not in LAYOUTS:
        raise ConfigError(f"{src}: layout: expected one of {list(LAYOUTS)}, got {layout!r}")
    cluster = _cluster(f"{src}: cluster", data["cluster"]) if "cluster" in data else None
    raw = dict(data, samples=samples, chunk=chunk, seed=seed, layout=layout, run=str(run.source))
    raw.pop("cluster", None)  # where it runs is not what it computes
    try:  # (the chunk's memory estimate: chunk × solver.n_save)
        return SweepConfig(data.get("name", path.stem), run, controllers, model, samples, chunk, seed, src, raw, layout,
                           cluster)
    except ValueError as exc:
        raise ConfigError(f"{src}: {exc}") from None


# ---------------------------------------------------------------------------------------------
# Tuning configurations (run + tunable gains + objective + optimiser + uncertainty)
# ---------------------------------------------------------------------------------------------

_TUNE_KEYS = {"name", "description", "run", "horizon", "samples", "seed", "eval_samples", "eval_seed", "gains",
              "objective", "optimizer", "solver", "uncertainty", "weight", "scenarios"}
_SCENARIO_KEYS = {"name", "run", "horizon", "samples", "seed", "weight", "objective"}
_GAIN_KEYS = {"shape", "low", "high"}
_OBJ_KEYS = {"transient", "w_error", "w_effort", "w_collision", "margin", "w_failure", "w_boundary"}
_OPT_KEYS = {"steps", "learning_rate", "schedule", "warmup", "clip", "patience", "min_delta", "checkpoint_every",
             "max_bad_steps"}
_TUNE_SOLVER_KEYS = {"solver", "max_steps", "checkpoints", "gradient"}
MAX_OPTIMIZER_STEPS = 100_000_000  # (steps, patience, ...): more is a typo


def load_tune(path: str | Path):
    """Read and validate a tuning config (``configs/tuning/*.toml``) into a
    :class:`~hyriso_jax.tune.TuneConfig` (nothing is computed); a shipped one also by name."""

    path = packaged_config(path)
    data = read_toml(path)
    src = str(path)
    _check_keys(src, data, _TUNE_KEYS, {"run", "gains"})
    run_path, run, horizon = _tune_run(path, data, f"{src}: ")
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
        for k in ("learning_rate", "clip", "min_delta"):
            if k in opt:
                opt[k] = _finite(f"{src}: optimizer.{k}", _number(f"{src}: optimizer.{k}", opt[k]))
        for k in ("steps", "warmup", "patience", "checkpoint_every", "max_bad_steps"):
            if k in opt:
                _int(f"{src}: optimizer.{k}", opt[k], 0, MAX_OPTIMIZER_STEPS)
        optimizer = OptimizerConfig(**opt)
        sol = dict(data.get("solver", {}))
        _check_keys(f"{src}: solver", sol, _TUNE_SOLVER_KEYS)
        gradient = sol.pop("gradient", "auto")  # checked by make_problem (objective.resolve_gradient)
        if "solver" in sol:
            if sol["solver"] not in SOLVERS:
                raise ConfigError(f"{src}: solver.solver: unknown {sol['solver']!r}; allowed: {list(SOLVERS)}")
            make = SOLVERS[sol["solver"]]
            sol["solver"] = None if make is None else make(*run.solver.tolerances())
        solver = dataclasses.replace(run.solver, **sol)
        unc = data.get("uncertainty", {"default": {"dist": "fixed"}})
        model = uncertainty_from_dict(unc, run.scenario.plant, f"{src}: uncertainty")
        samples = _int(f"{src}: samples", data.get("samples", 16), 1, MAX_SAMPLES)
        eval_samples = _int(f"{src}: eval_samples", data.get("eval_samples", 64), 1, MAX_SAMPLES)
        seed = _int(f"{src}: seed", data.get("seed", 0), 0)
        eval_seed = _int(f"{src}: eval_seed", data.get("eval_seed", seed + 1), 0)
        for k, v in (("seed", seed), ("eval_seed", eval_seed)):
            if v >= 2**32:
                raise ConfigError(f"{src}: {k}: must be below 2**32, got {v}")
        problem = make_problem(run.scenario, model, objective, specs, seed, solver, gradient)
        weight = _weight(f"{src}: weight", data.get("weight", 1.0))
        scenarios = _tune_scenarios(src, path, data, run_path, obj, unc, specs, seed, sol, gradient)
    except (TuneError, ValueError, TypeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{src}: {exc}") from None
    return TuneConfig(name=data.get("name", path.stem), problem=problem, optimizer=optimizer, samples=samples,
                      eval_samples=eval_samples, eval_seed=eval_seed, run_path=str(run_path), horizon=horizon,
                      raw=data, source=src, uncertainty_raw=unc, weight=weight, scenarios=scenarios)


def _tune_run(path: Path, table: Mapping[str, Any], where: str):
    """``(run path, run config, horizon or None)`` of a tuning job's ``run`` (relative to the job's
    file, then to the working directory) with its ``horizon`` override."""
    run_path = path.parent / table["run"] if (path.parent / table["run"]).is_file() else Path(table["run"])
    run = load_run(run_path)
    horizon = None
    if "horizon" in table:
        horizon = _number(f"{where}horizon", table["horizon"])
        if not (horizon > 0 and math.isfinite(horizon)):
            raise ConfigError(f"{where}horizon: expected a finite number > 0, got {horizon}")
        run = with_horizon(run, horizon)
    return run_path, run, horizon


def _weight(where: str, v) -> float:
    v = _number(where, v)
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{where}: expected a finite number > 0, got {v}")
    return float(v)


def _tune_scenarios(src, path, data, run_path, obj, unc, specs, seed, sol, gradient):
    """The ``[[scenarios]]`` of a tuning job: further runs tuned with the same gains, each with its
    own horizon, samples, seed, weight and objective overrides (over the job's ``[objective]``);
    the job's ``[uncertainty]`` and ``[solver]`` apply to each (on its run's solver settings)."""
    entries = data.get("scenarios", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(f"{src}: scenarios: expected an array of tables ([[scenarios]])")
    names = {Path(run_path).stem}
    out = []
    for k, e in enumerate(entries):
        where = f"{src}: scenarios[{k}]"
        _check_keys(where, e, _SCENARIO_KEYS, {"run"})
        rp, run, horizon = _tune_run(path, e, f"{where}.")
        name = e.get("name", rp.stem)
        if not isinstance(name, str) or not name.isidentifier() or name in names:
            raise ConfigError(f"{where}.name: {name!r} must be a unique identifier (the names so far: {sorted(names)})")
        names.add(name)
        over = e.get("objective", {})
        if not isinstance(over, dict):
            raise ConfigError(f"{where}.objective: expected a table of objective weights")
        _check_keys(f"{where}.objective", over, _OBJ_KEYS)
        merged = {**obj, **over}
        objective = make_objective(**{kk: _number(f"{where}.objective.{kk}", v) for kk, v in merged.items()})
        solver = dataclasses.replace(run.solver, **sol)
        model = uncertainty_from_dict(unc, run.scenario.plant, f"{where}: uncertainty")
        samples = _int(f"{where}.samples", e.get("samples", 16), 1, MAX_SAMPLES)
        sseed = _int(f"{where}.seed", e.get("seed", seed), 0)
        if sseed >= 2**32:
            raise ConfigError(f"{where}.seed: must be below 2**32, got {sseed}")
        try:
            problem = make_problem(run.scenario, model, objective, specs, sseed, solver, gradient)
        except (TuneError, ValueError) as exc:
            raise ConfigError(f"{where} ({rp.name}): {exc}") from None
        out.append(TuningScenario(name, problem, samples, _weight(f"{where}.weight", e.get("weight", 1.0)), str(rp), horizon))
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# Writing run configs (the tuner's gain files)
# ---------------------------------------------------------------------------------------------


def controller_table(ctrl) -> dict[str, Any]:
    """The ``[controller]`` table of a built-in controller, every gain written out (Λ and Γ as
    their diagonals; a ConfigError for a non-diagonal one)."""
    tbl: dict[str, Any] = {"kind": controller_kind(ctrl)}
    for name in ("lam", "gamma"):
        if hasattr(ctrl, name):
            m = np.asarray(getattr(ctrl, name))
            if np.any(m != np.diag(np.diagonal(m))):
                raise ConfigError(f"controller.{name}: a non-diagonal matrix cannot be written to TOML")
    tbl["lam"] = np.diagonal(np.asarray(ctrl.lam)).tolist()
    tbl["ks"] = np.asarray(ctrl.ks).tolist()
    if hasattr(ctrl, "gamma"):
        tbl["gamma"] = np.diagonal(np.asarray(ctrl.gamma)).tolist()
    for name in ("rho", "eps"):
        if hasattr(ctrl, name):
            tbl[name] = float(getattr(ctrl, name))
    tbl["theta0"] = np.asarray(ctrl.theta0).tolist()
    tbl["feedforward"] = bool(ctrl.feedforward)
    tbl["pinv_threshold"] = float(ctrl.pinv_threshold)
    tbl["pinv_max_damping"] = float(ctrl.pinv_max_damping)
    if getattr(ctrl, "adaptation_gains", None) is not None:
        tbl["adaptation_gains"] = np.asarray(ctrl.adaptation_gains).tolist()
    return tbl


def gains_toml(cfg, sc: Scenario, name: str, summary: Mapping[str, Any]) -> str:
    """A run config on the tuning job's run file with ``sc``'s gains, plus a ``[sweep]`` table (the
    tuner's uncertainty model on the held-out seed): ``hyriso run FILE`` runs the nominal plant,
    ``hyriso sweep FILE --out DIR`` sweeps the held-out samples.  ``cfg`` is a
    :class:`~hyriso_jax.tune.TuneConfig`."""
    run_path = Path(cfg.run_path).resolve()
    table: dict[str, Any] = {"base": str(run_path), "name": name}
    if cfg.horizon is not None:
        table["horizon"] = float(cfg.horizon)
    table["controller"] = controller_table(sc.controller)
    for cls, sec in ((ObstacleAvoidance, "obstacles"), (JointLimits, "joint_limits")):
        for st in sc.subtasks:
            if isinstance(st, cls):
                table[sec] = {"weight": float(st.weight)}
                break
    sol = cfg.problem.solver
    table["solver"] = {"max_steps": sol.max_steps, **({"checkpoints": sol.checkpoints} if sol.checkpoints else {})}
    table["sweep"] = {"samples": cfg.eval_samples, "chunk": min(cfg.eval_samples, 64), "seed": cfg.eval_seed,
                      "uncertainty": dict(cfg.uncertainty_raw)}
    head = (f"# Written by `hyriso tune` ({cfg.name}): the run {run_path.name} with the gains below.\n"
            f"# best step {summary['best_step']}, training loss {summary['best_loss']:.6g} "
            f"(initial {summary['initial_loss']:.6g}).\n")
    return head + write_toml(table)
