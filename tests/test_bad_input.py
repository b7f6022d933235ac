"""Bad numbers in configs and constructors are refused before any compute (issue "results users
can trust"): NaN and ±inf anywhere (TOML's ``nan`` / ``inf`` and the config layer's expression
strings such as ``"inf"``), and sizes that cannot fit in memory.  Every TOML case must raise a
ConfigError naming the file and the field; every Python case a ValueError naming the field.
None of these tests may compile anything (checked by the ``no_compute`` fixture)."""

import math
import re
from pathlib import Path

import diffrax
import jax.monitoring
import numpy as np
import pytest

import hyriso_jax as hj
from hyriso_jax.config import load_robot, load_run, load_sweep, load_tune
from hyriso_jax.robot import paper_robot
from hyriso_jax.runner import RunConfig
from hyriso_jax.simulation import SolverConfig
from hyriso_jax.sweep import SweepConfig
from hyriso_jax.toml_io import ConfigError
from hyriso_jax.uncertainty import make_uncertainty

CONFIGS = Path(hj.__file__).resolve().parent / "configs"
CIRCLE = CONFIGS / "paper" / "circle_adaptive.toml"
LINES = CONFIGS / "paper" / "lines_adaptive_subtask.toml"
ROBOT = CONFIGS / "robots" / "paper_2R2S.toml"
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@pytest.fixture(autouse=True)
def no_compute(monkeypatch):
    """Fail a test that starts a solve (``diffrax.diffeqsolve`` is not reached) or compiles
    anything larger than JAX's per-primitive programs of eager array constructors (< 1 s in all)."""
    seen = []

    def solve(*a, **k):
        raise AssertionError("a solve was started")

    def listener(event, duration, **kw):
        if event == _COMPILE_EVENT:
            seen.append(duration)

    monkeypatch.setattr(diffrax, "diffeqsolve", solve)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert sum(seen) < 1.0, f"compiled for {sum(seen):.2f} s ({len(seen)} programs)"


def _write(tmp_path, text, name="bad.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _raises(loader, path: Path, field: str):
    with pytest.raises(ConfigError, match=re.escape(field)) as exc:
        loader(path)
    assert str(path) in str(exc.value), str(exc.value)
    return str(exc.value)


# ---------------------------------------------------------------------------------------------
# run configs: (extra TOML lines on a shipped base, the field the error must name)
# ---------------------------------------------------------------------------------------------

# on circle_adaptive.toml; each case's TOML text is appended after `base = ...`
RUN_CASES = [
    # top level
    ("horizon = inf", "horizon"),
    ("horizon = nan", "horizon"),
    ('horizon = "inf"', "horizon"),
    ('horizon = "2*inf"', "horizon"),
    ("q0 = [nan, 0.0, 0.0, 0.0]", "q0"),
    ('q0 = ["inf", 0.0, 0.0, 0.0]', "q0"),
    ("qd0 = [0.0, -inf, 0.0, 0.0]", "qd0"),
    # references
    ('[reference]\nkind = "circle"\ncenter = [nan, 2.5]', "reference.center"),
    ('[reference]\nkind = "circle"\nradii = [inf, 1.0]', "reference.radii"),
    ('[reference]\nkind = "circle"\nomega = nan', "reference.omega"),
    ('[reference]\nkind = "circle"\nomega = "inf"', "reference.omega"),
    ('[reference]\nkind = "circle"\nphase = "-inf"', "reference.phase"),
    ('[reference]\nkind = "waypoints"\ntimes = [0.0, nan]\npoints = [[0.0, 1.0], [1.0, 1.0]]', "reference.times"),
    ('[reference]\nkind = "waypoints"\ntimes = [0.0, inf]\npoints = [[0.0, 1.0], [1.0, 1.0]]', "reference.times"),
    ('[reference]\nkind = "waypoints"\ntimes = [0.0, 1.0]\npoints = [[0.0, 1.0], [inf, 1.0]]', "reference.points[1]"),
    ('[reference]\nkind = "setpoint"\npoint = [nan, 1.0]', "reference.point"),
    ('[reference]\nkind = "setpoint"\npoint = [0.0, "inf"]', "reference.point"),
    # controller gains
    ("[controller]\nlam = nan", "controller.lam"),
    ("[controller]\nlam = [18.0, inf]", "controller.lam"),
    ("[controller]\nks = inf", "controller.ks"),
    ('[controller]\ngamma = "inf"', "controller.gamma"),
    ("[controller]\nrho = inf", "controller.rho"),
    ("[controller]\nrho = nan", "controller.rho"),
    ("[controller]\neps = nan", "controller.eps"),
    ("[controller]\ntheta0 = nan", "controller.theta0"),
    ("[controller]\ntheta0 = inf", "controller.theta0"),
    ("[controller]\npinv_threshold = inf", "controller.pinv_threshold"),
    ("[controller]\npinv_max_damping = nan", "controller.pinv_max_damping"),
    ("[controller]\nadaptation_gains = [1.0, 1.0, inf, 1.0]", "controller.adaptation_gains"),
    ('[controller]\nkind = "robust"\nrho = inf', "controller.rho"),
    ('[controller]\nkind = "robust"\neps = inf', "controller.eps"),
    # disturbance
    ('[disturbance]\nkind = "step"\nforce = [nan, 1.0]', "disturbance.force"),
    ('[disturbance]\nkind = "step"\nforce = [-2.0, inf]', "disturbance.force"),
    ('[disturbance]\nkind = "step"\nforce = [-2.0, 1.0]\nonset = inf', "disturbance.onset"),
    ('[disturbance]\nkind = "step"\nforce = [-2.0, 1.0]\nonset = nan', "disturbance.onset"),
    # solver
    ("[solver]\nrtol = nan", "solver.rtol"),
    ("[solver]\natol = inf", "solver.atol"),
    ('[solver]\natol = "inf"', "solver.atol"),
    ("[solver]\ndt0 = nan", "solver.dt0"),
    ("[solver]\ndt0 = inf", "solver.dt0"),
    ("[solver]\nsigma_stop = inf", "solver.sigma_stop"),
    ("[solver]\nqd_stop = nan", "solver.qd_stop"),
    ("[solver]\nqd_stop = inf", "solver.qd_stop"),
    ("[solver]\nmax_steps = inf", "solver.max_steps"),
    ("[solver]\nmax_steps = 1_000_000_000", "solver.max_steps"),
    ("[solver]\nn_save = 1_000_000_000_000", "solver.n_save"),
    ("[solver]\nn_save = nan", "solver.n_save"),
    ("[solver]\ncheckpoints = 1_000_000_000", "solver.checkpoints"),
]

# on lines_adaptive_subtask.toml (obstacles) and with joint limits added
LINES_CASES = [
    ("[obstacles]\ncenters = [[nan, 1.5], [1.5, 1.5]]", "obstacles.centers[0]"),
    ("[obstacles]\ncenters = [[0.5, 1.5], [1.5, inf]]", "obstacles.centers[1]"),
    ("[obstacles]\nr = nan", "obstacles.r"),
    ("[obstacles]\nR = inf", "obstacles.R"),
    ("[obstacles]\nr = [0.3, nan]", "obstacles.r"),
    ("[obstacles]\nweight = inf", "obstacles.weight"),
    ("[obstacles]\nweight = nan", "obstacles.weight"),
    ("[obstacles]\nsoftening = nan", "obstacles.softening"),
    ('[obstacles]\nsoftening = "inf"', "obstacles.softening"),
    ("[obstacles]\npoints = [{ link = 3, sigma = nan }]", "obstacles.points[0].sigma"),
    ("[joint_limits]\nq_min = [nan, -1.0, -1.0, -1.0]\nq_max = [1.0, 1.0, 1.0, 1.0]", "joint_limits.q_min"),
    ("[joint_limits]\nq_min = [-1.0, -1.0, -1.0, -1.0]\nq_max = [1.0, nan, 1.0, 1.0]", "joint_limits.q_max"),
    ('[joint_limits]\nq_min = [-1.0, -1.0, -1.0, -1.0]\nq_max = [1.0, 1.0, "nan", 1.0]', "joint_limits.q_max"),
    ("[joint_limits]\nq_min = [-1.0, -1.0, -1.0, -1.0]\nq_max = [1.0, 1.0, 1.0, 1.0]\nweight = inf", "joint_limits.weight"),
    ("[joint_limits]\nq_min = [-1.0, -1.0, -1.0, -1.0]\nq_max = [1.0, 1.0, 1.0, 1.0]\nsoftening = nan",
     "joint_limits.softening"),
    ("[joint_centring]\nweight = nan", "joint_centring.weight"),
    ("[joint_centring]\nweight = -1.0", "joint_centring.weight"),
    ("[joint_centring]\nweight = 1.0\ncenter = [0.0, 0.0, inf, 0.0]", "joint_centring.center"),
    ("[joint_centring]\nweight = 1.0\ncenter = [0.0, 0.0, 0.0]", "joint_centring.center"),
    ("[joint_centring]\ncenter = [0.0, 0.0, 0.0, 0.0]", "joint_centring"),
    ('joint_centring = "strong"', "joint_centring: expected a table"),
]


@pytest.mark.parametrize("text,field", RUN_CASES, ids=[f"{f}={t.splitlines()[-1]}" for t, f in RUN_CASES])
def test_run_config_refuses(tmp_path, text, field):
    p = _write(tmp_path, f'base = "{CIRCLE}"\n{text}\n')
    _raises(load_run, p, field)


@pytest.mark.parametrize("text,field", LINES_CASES, ids=[f"{f}={t.splitlines()[-1]}" for t, f in LINES_CASES])
def test_run_config_refuses_subtasks(tmp_path, text, field):
    p = _write(tmp_path, f'base = "{LINES}"\n{text}\n')
    _raises(load_run, p, field)


def test_joint_limits_inf_means_not_limited(tmp_path):
    p = _write(tmp_path, f'base = "{LINES}"\n[joint_limits]\nq_min = ["-inf", -1.0, -inf, -1.0]\n'
                         'q_max = ["inf", 1.0, inf, 1.0]\n')
    limits = load_run(p).scenario.limits
    assert limits.active == (False, True, False, True)


# ---------------------------------------------------------------------------------------------
# robot files: (a substitution in paper_2R2S.toml, the field)
# ---------------------------------------------------------------------------------------------

ROBOT_CASES = [
    ("length = 1.0", "length = nan", "links[0].length"),
    ("length = 1.0", "length = inf", "links[0].length"),
    ("mass = 0.3", "mass = nan", "links[0].mass"),
    ("mass = 0.51                   # at", "mass = inf #", "links[2].mass"),
    ("inertia = 0.025", "inertia = inf", "links[0].inertia"),
    ("motor_mass = 0.1", "motor_mass = nan", "links[1].motor_mass"),
    ("k = 0.03", "k = nan", "shared.k"),
    ("d = 0.05", "d = inf", "shared.d"),
    ('stiffness = "k"', "stiffness = inf", "links[2].stiffness"),
    ('damping = "d"', "damping = nan", "links[2].damping"),
    ("a1 = 2.0", "a1 = inf", "groups.a1"),
    ("a2 = 0.1", "a2 = nan", "groups.a2"),
    ("gravity = [0.0, 0.0]", "gravity = [nan, 0.0]", "gravity[0]"),
    ("gravity = [0.0, 0.0]", "gravity = [0.0, -inf]", "gravity[1]"),
    ("end_effector_mass = 0.25", "end_effector_mass = inf", "end_effector_mass"),
    ("end_effector_mass = 0.25", "end_effector_mass = nan", "end_effector_mass"),
    ("gravity = [0.0, 0.0]", "gravity = [0.0, 0.0]\nbase = 5", "base: expected the path of another TOML file"),
]


@pytest.mark.parametrize("old,new,field", ROBOT_CASES, ids=[f"{f}={n}" for _, n, f in ROBOT_CASES])
def test_robot_file_refuses(tmp_path, old, new, field):
    text = ROBOT.read_text()
    assert old in text
    p = _write(tmp_path, text.replace(old, new, 1), "robot.toml")
    _raises(load_robot, p, field)


def test_run_config_with_bad_robot_file(tmp_path):
    """A run config naming a robot file with a bad number: the error names the robot file."""
    r = _write(tmp_path, ROBOT.read_text().replace("a1 = 2.0", "a1 = nan"), "robot.toml")
    p = _write(tmp_path, f'base = "{CIRCLE}"\nrobot = "{r}"\n')
    with pytest.raises(ConfigError, match=re.escape(f"{r}: groups.a1: must be finite")):  # the robot file's field
        load_run(p)


# ---------------------------------------------------------------------------------------------
# sweep configs
# ---------------------------------------------------------------------------------------------

_SWEEP_HEAD = """name = "bad"
run = "{run}"
{top}
[controllers.adaptive]
kind = "adaptive"
{ctrl}
[uncertainty]
{unc}
"""

SWEEP_CASES = [
    (dict(top="samples = inf"), "samples"),
    (dict(top="samples = 10_000_000_000"), "samples"),
    (dict(top="chunk = 10_000_000_000"), "chunk"),
    (dict(top="chunk = nan"), "chunk"),
    (dict(top="seed = nan"), "seed"),
    (dict(top="seed = 10_000_000_000"), "seed"),
    (dict(ctrl="lam = inf"), "controllers.adaptive.lam"),
    (dict(ctrl="gamma = nan"), "controllers.adaptive.gamma"),
    (dict(unc='default = { dist = "uniform_rel", rel = nan }'), "default.rel"),
    (dict(unc='default = { dist = "lognormal", sigma = inf }'), "default.sigma"),
    (dict(unc='params.m1 = { dist = "uniform", low = 0.1, high = inf }'), "params.m1.high"),
    (dict(unc='params.m1 = { dist = "uniform", low = nan, high = 1.0 }'), "params.m1.low"),
    (dict(unc='params.L1 = { dist = "uniform_rel", rel = "inf" }'), "params.L1.rel"),
    (dict(unc="q0.halfwidth = nan"), "q0.halfwidth"),
    (dict(unc="q0.halfwidth = [0.1, 0.1, inf, 0.1]"), "q0.halfwidth"),
    (dict(unc="disturbance.magnitude_rel = inf"), "disturbance.magnitude_rel"),
    (dict(unc="disturbance.angle = nan"), "disturbance.angle"),
    (dict(unc='disturbance.onset = "inf"'), "disturbance.onset"),
    (dict(unc="obstacles.halfwidth = nan"), "obstacles.halfwidth"),
]


def _sweep_text(run=CIRCLE, top="samples = 8\nchunk = 4", ctrl="lam = 18.0",
                unc='default = { dist = "uniform_rel", rel = 0.2 }'):
    return _SWEEP_HEAD.format(run=run, top=top, ctrl=ctrl, unc=unc)


@pytest.mark.parametrize("kw,field", SWEEP_CASES, ids=[f"{f}={list(k.values())[0]}" for k, f in SWEEP_CASES])
def test_sweep_config_refuses(tmp_path, kw, field):
    p = _write(tmp_path, _sweep_text(**kw))
    _raises(load_sweep, p, field)


def test_sweep_refuses_a_chunk_that_cannot_fit_in_memory(tmp_path):
    run = _write(tmp_path, f'base = "{CIRCLE}"\n[solver]\nn_save = 5_000_000\n', "run.toml")
    p = _write(tmp_path, _sweep_text(run=run, top="samples = 1000\nchunk = 64"))
    msg = _raises(load_sweep, p, "chunk")
    assert "solver.n_save" in msg and "GiB" in msg
    # a narrower chunk of the same run fits (the samples run chunk by chunk)
    ok = _write(tmp_path, _sweep_text(run=run, top="samples = 1000\nchunk = 1"), "ok.toml")
    assert load_sweep(ok).chunk == 1


def test_sweep_cli_overrides_are_checked(tmp_path):
    p = _write(tmp_path, _sweep_text())
    _raises(lambda q: load_sweep(q, samples=10**12), p, "samples")
    _raises(lambda q: load_sweep(q, chunk=10**12), p, "chunk")


# ---------------------------------------------------------------------------------------------
# tuning configs
# ---------------------------------------------------------------------------------------------

TUNE_CASES = [
    ("horizon = inf", "horizon"),
    ("horizon = nan", "horizon"),
    ("samples = 10_000_000_000", "samples"),
    ("eval_samples = 10_000_000_000", "eval_samples"),
    ("[gains]\nlam = { low = nan, high = 60.0 }", "gains.lam.low"),
    ("[gains]\nlam = { low = inf }", "gains.lam.low"),
    ("[gains]\nlam = { low = 1.0, high = nan }", "gains.lam"),
    ('[gains]\nlam = { low = 1.0, high = "nan" }', "gains.lam"),
    ("[gains]\nlam = {}\n[objective]\nw_error = nan", "objective.w_error"),
    ("[gains]\nlam = {}\n[objective]\ntransient = inf", "objective.transient"),
    ('[gains]\nlam = {}\n[objective]\nmargin = "inf"', "objective.margin"),
    ("[gains]\nlam = {}\n[optimizer]\nlearning_rate = nan", "optimizer.learning_rate"),
    ("[gains]\nlam = {}\n[optimizer]\nclip = inf", "optimizer.clip"),
    ("[gains]\nlam = {}\n[optimizer]\nmin_delta = nan", "optimizer.min_delta"),
    ("[gains]\nlam = {}\n[optimizer]\nmin_delta = inf", "optimizer.min_delta"),
    ("[gains]\nlam = {}\n[optimizer]\nsteps = inf", "optimizer.steps"),
    ("[gains]\nlam = {}\n[optimizer]\nsteps = 10_000_000_000", "optimizer.steps"),
    ("[gains]\nlam = {}\n[solver]\nmax_steps = 1_000_000_000", "solver.max_steps"),
    ('[gains]\nlam = {}\n[uncertainty]\ndefault = { dist = "uniform_rel", rel = nan }', "default.rel"),
]


@pytest.mark.parametrize("text,field", TUNE_CASES, ids=[f"{f}={t.splitlines()[-1]}" for t, f in TUNE_CASES])
def test_tune_config_refuses(tmp_path, text, field):
    head = f'name = "bad"\nrun = "{CIRCLE}"\n'
    if not text.startswith("[gains]"):
        text = text + "\n[gains]\nlam = {}"
    p = _write(tmp_path, head + text + "\n")
    _raises(load_tune, p, field)


# ---------------------------------------------------------------------------------------------
# Python constructors: ValueError naming the field
# ---------------------------------------------------------------------------------------------

nan, inf = math.nan, math.inf


def _robot():
    return paper_robot()


def _py_cases():
    from hyriso_jax import controllers as C
    from hyriso_jax import disturbances as D
    from hyriso_jax import references as R
    from hyriso_jax import subtasks as S
    from hyriso_jax.gains import GainSpec
    from hyriso_jax.objective import make_objective
    from hyriso_jax.robot import LinkSpec, make_robot

    pts = [(2, 0.0)]
    link = dict(kind="rigid", joint="revolute", length=1.0, mass=0.3, inertia=0.025, joint_group="a")
    return [
        (lambda: make_robot([LinkSpec(**dict(link, length=nan))], {"a": 1.0}), "links[0].length"),
        (lambda: make_robot([LinkSpec(**dict(link, mass=inf))], {"a": 1.0}), "links[0].mass"),
        (lambda: make_robot([LinkSpec(**link)], {"a": 1.0}, gravity=(0.0, nan)), "gravity[1]"),
        (lambda: make_robot([LinkSpec(**link)], {"a": inf}), "groups.a"),
        (lambda: make_robot([LinkSpec(**link)], {"a": 1.0}, end_effector_mass=nan), "end_effector_mass"),
        (lambda: C.RobustController(_robot(), rho=inf), "rho"),
        (lambda: C.RobustController(_robot(), eps=nan), "eps"),
        (lambda: C.AdaptiveController(_robot(), gamma=inf), "gamma"),
        (lambda: C.AdaptiveController(_robot(), lam=nan), "lam"),
        (lambda: R.Circle(center=(nan, 0.0)), "circle.center"),
        (lambda: R.Circle(radii=(1.0, inf)), "circle.radii"),
        (lambda: R.Circle(omega=inf), "circle.omega"),
        (lambda: R.Circle(phase=nan), "circle.phase"),
        (lambda: R.Waypoints([0.0, nan], [[0.0, 0.0], [1.0, 1.0]]), "waypoints.times"),
        (lambda: R.Waypoints([0.0, 1.0], [[0.0, 0.0], [inf, 1.0]]), "waypoints.points"),
        (lambda: R.SetPoint((0.0, nan)), "setpoint.point"),
        (lambda: D.StepForce((nan, 1.0), 8.0), "disturbance.force"),
        (lambda: D.StepForce((-2.0, 1.0), inf), "disturbance.onset"),
        (lambda: S.ObstacleAvoidance([[nan, 1.0]], 0.3, 0.7, pts), "obstacles.centers"),
        (lambda: S.ObstacleAvoidance([[1.0, 1.0]], nan, 0.7, pts), "obstacles"),
        (lambda: S.ObstacleAvoidance([[1.0, 1.0]], 0.3, inf, pts), "obstacles.R"),
        (lambda: S.ObstacleAvoidance([[1.0, 1.0]], 0.3, 0.7, [(2, nan)]), "obstacles.points"),
        (lambda: S.ObstacleAvoidance([[1.0, 1.0]], 0.3, 0.7, pts, weight=inf), "obstacles.weight"),
        (lambda: S.ObstacleAvoidance([[1.0, 1.0]], 0.3, 0.7, pts, softening=nan), "obstacles.softening"),
        (lambda: S.JointLimits([nan, -1.0], [1.0, 1.0]), "joint_limits.q_min"),
        (lambda: S.JointLimits([-1.0, -1.0], [1.0, nan]), "joint_limits.q_max"),
        (lambda: S.JointLimits([-1.0, -1.0], [1.0, 1.0], weight=nan), "joint_limits.weight"),
        (lambda: S.JointLimits([-1.0, -1.0], [1.0, 1.0], softening=inf), "joint_limits.softening"),
        (lambda: S.JointCentring([0.0, nan]), "joint_centring.center"),
        (lambda: S.JointCentring([0.0, 0.0], weight=inf), "joint_centring.weight"),
        (lambda: SolverConfig(n_save=10**12), "solver.n_save"),
        (lambda: SolverConfig(max_steps=10**9), "solver.max_steps"),
        (lambda: SolverConfig(rtol=nan), "solver.rtol"),
        (lambda: SolverConfig(dt0=inf), "solver.dt0"),
        (lambda: GainSpec("lam", low=nan), "gains.lam.low"),
        (lambda: GainSpec("lam", low=1.0, high=nan), "gains.lam"),
        (lambda: make_objective(w_effort=inf), "objective.w_effort"),
        (lambda: make_uncertainty(_robot(), q0_halfwidth=nan), "q0.halfwidth"),
        (lambda: make_uncertainty(_robot(), force_rel=inf), "disturbance.magnitude_rel"),
        (lambda: make_uncertainty(_robot(), onset_halfwidth=nan), "disturbance.onset"),
        (lambda: make_uncertainty(_robot(), obstacle_halfwidth=inf), "obstacles.halfwidth"),
        (lambda: make_uncertainty(_robot(), default={"dist": "uniform", "low": 0.0, "high": inf}), "default.high"),
    ]


PY_CASES = _py_cases()


@pytest.mark.parametrize("k", range(len(PY_CASES)), ids=[f for _, f in PY_CASES])
def test_python_constructor_refuses(k):
    build, field = PY_CASES[k]
    with pytest.raises(ValueError, match=re.escape(field)):
        build()


def test_sweep_config_python_refuses_sizes():
    run = load_run(CIRCLE)
    ctrl = {"a": run.scenario.controller}
    model = make_uncertainty(run.scenario.plant)
    with pytest.raises(ValueError, match="samples"):
        SweepConfig("x", run, ctrl, model, 10**12, 64, 0)
    with pytest.raises(ValueError, match="chunk"):
        SweepConfig("x", run, ctrl, model, 1000, 10**12, 0)
    big = RunConfig(run.name, run.scenario, SolverConfig(n_save=5_000_000), run.source)
    with pytest.raises(ValueError, match=r"chunk.*n_save"):
        SweepConfig("x", big, ctrl, model, 1000, 64, 0)
    assert SweepConfig("x", big, ctrl, model, 1000, 1, 0).chunk == 1
    assert np.isfinite(float(run.scenario.t1))
