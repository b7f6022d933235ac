"""The paper's eight runs on four programs (``hyriso_jax.batch.share_programs``; ``hyriso reproduce``
keeps one program per run): the switched-off copies, the grouping, and ``reproduce --quick`` end to
end (the one test that runs it): its compile count, its results against the per-run solves of the
configs as written, every file it writes and its verdicts."""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax.batch import program_count, share_programs  # noqa: E402
from hyriso_jax.disturbances import ForceFunction  # noqa: E402
from hyriso_jax.metrics import SCALAR_METRICS  # noqa: E402
from hyriso_jax.paper import RUN_NAMES, judge_claims, load_paper_runs, reproduce  # noqa: E402
from hyriso_jax.runner import RunConfig, execute  # noqa: E402
from hyriso_jax.simulation import jump_times  # noqa: E402
from hyriso_jax.subtasks import JointCentring, JointLimits, ObstacleAvoidance, null_space_velocity  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
ARRAYS = ("q", "qd", "x", "xd", "e", "p", "s", "sigma_min")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs():
    return load_paper_runs(CONFIGS, quick=True)


def test_the_eight_runs_share_four_programs(runs):
    assert program_count(runs) == 8
    shared = share_programs(runs)
    assert list(shared) == list(RUN_NAMES)
    assert program_count(shared) == 4
    for name, rc in shared.items():
        own = runs[name].scenario
        sc = rc.scenario
        if name.startswith("circle"):
            assert sc.subtasks == () and sc.disturbance is not None
            if own.disturbance is None:  # F = 0 from t = inf: no force, no breakpoint inside the horizon
                np.testing.assert_array_equal(np.asarray(sc.disturbance.force), [0.0, 0.0])
                assert float(sc.disturbance.onset) == np.inf
                assert np.all(np.asarray(jump_times(sc)) > float(sc.t1))
            else:
                assert sc.disturbance is own.disturbance
        else:
            assert sc.disturbance is None and len(sc.subtasks) == 1
            assert float(sc.subtasks[0].weight) == (1.0 if own.subtasks else 0.0)
        # everything else is the run's own
        assert sc.plant is own.plant and sc.controller is own.controller and sc.reference is own.reference
        assert rc.solver == runs[name].solver and float(sc.t1) == float(own.t1)


psi = eqx.filter_jit(null_space_velocity)


def test_switched_off_subtasks_have_no_null_space_velocity(runs):
    rc = runs["lines_adaptive_subtask"]
    q = rc.scenario.q0 + 0.3
    robot = rc.scenario.plant
    paper_obstacles = rc.scenario.subtasks[0]
    near = np.asarray(paper_obstacles.points(robot, q))[0] + np.array([0.1, 0.0])  # an obstacle within R of a point
    obstacles = ObstacleAvoidance(near, 0.05, 0.3, [(links, float(sig)) for links, sig in
                                                   zip(paper_obstacles.links, np.asarray(paper_obstacles.sigmas))], weight=1.0)
    limits = JointLimits([-2.0, -2.0, -np.inf, -1.0], [2.0, 2.0, np.inf, 1.0], weight=3.0)
    centring = JointCentring(np.zeros(4), weight=2.0)
    for st in (obstacles, limits, centring):
        assert isinstance(st, (ObstacleAvoidance, JointLimits, JointCentring))
        assert np.any(np.asarray(psi((st,), robot, q)) != 0.0)
        off = st.switched_off()
        assert jax.tree.structure(off) == jax.tree.structure(st)  # the same program
        np.testing.assert_array_equal(np.asarray(psi((off,), robot, q)), np.zeros(4))


def test_runs_without_a_switched_off_copy_keep_their_own_program(runs):
    """A disturbance that has no switched-off copy (a general force function) is not added to a
    run that lacks it: those runs keep two programs."""
    circle = {n: rc for n, rc in runs.items() if n.startswith("circle_adaptive")}
    d = ForceFunction(lambda t: np.array([1.0, 0.0]) * t)
    assert d.switched_off() is None
    rc = circle["circle_adaptive_disturbed"]
    circle["circle_adaptive_disturbed"] = RunConfig(rc.name, dataclasses.replace(rc.scenario, disturbance=d), rc.solver)
    shared = share_programs(circle)
    assert shared["circle_adaptive"].scenario.disturbance is None
    assert program_count(shared) == 2


def _max_rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.nanmax(np.abs(a))
    return float(np.nanmax(np.abs(a - b)) / scale) if scale > 0 else float(np.nanmax(np.abs(a - b)))


@pytest.mark.slow
def test_reproduce_quick_compiles_each_run_once_equal_to_the_per_run_solves(runs, tmp_path, monkeypatch):
    """``reproduce --quick`` compiles at most one closed-loop program per run (counted with JAX's
    compile events; fewer if this process compiled some already), and its results, with two runs
    compiling and running side by side in threads, are the per-run solves of the configs (one
    after the other) to the last bit (it does not use ``share_programs``, which agrees only to
    rounding)."""
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    compiled = []

    def on_duration(event, secs, fun_name="", **kw):
        if event == COMPILE_EVENT and "simulate_with_metrics" in fun_name:
            compiled.append(fun_name)

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    try:
        res = reproduce(tmp_path, quick=True, config_dir=CONFIGS, progress=False, workers=2)
    finally:
        jax.monitoring.unregister_event_duration_listener(on_duration)
    assert 1 <= len(compiled) <= len(RUN_NAMES), compiled
    written = json.loads((tmp_path / "results.json").read_text())
    for name in RUN_NAMES:
        own = execute(runs[name])
        tol = 0.0
        with np.load(tmp_path / name / "trajectory.npz") as z:
            for k in ARRAYS:
                assert _max_rel(getattr(own.trajectory, k), z[k]) <= tol, (name, k, _max_rel(getattr(own.trajectory, k), z[k]))
        for k in ("rms_error", "rms_error_after_transient", "final_error", "effort", "n_steps"):
            assert abs(written[name][k] - own.metrics[k]) <= tol * abs(own.metrics[k]), (name, k)
    _check_written(tmp_path, res)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_reproduce_refuses_a_bad_number_of_workers_before_writing_anything(workers, tmp_path):
    with pytest.raises(ValueError, match=r"workers: expected a whole number >= 1 or None") as exc:
        reproduce(tmp_path / "out", quick=True, config_dir=CONFIGS, progress=False, workers=workers)
    assert repr(workers) in str(exc.value)
    assert not (tmp_path / "out").exists()


def _check_written(out, res):
    """Every file ``reproduce --quick`` promises, and verdicts that are ``judge_claims`` of the
    written metrics."""
    results = json.loads((out / "results.json").read_text())
    assert set(results) == set(RUN_NAMES)
    for name in RUN_NAMES:
        for k in SCALAR_METRICS:
            assert k in results[name], (name, k)
        assert results[name]["status_name"] == "success", name
        for f in ("summary.json", "trajectory.npz", "pose.png", "error.png"):
            assert (out / name / f).is_file(), (name, f)
    for f in ("fig2_circle_poses.png", "fig3_circle_errors.png", "fig4_lines_poses.png", "fig5_lines_errors.png"):
        assert (out / f).read_bytes()[:8] == PNG_MAGIC, f
    md = (out / "results.md").read_text()
    assert "Quick mode" in md
    for name in RUN_NAMES:
        assert f"| {name} |" in md
    claims = json.loads((out / "claims.json").read_text())
    again = judge_claims({n: {k: (float(v) if v in ("inf", "-inf", "nan") else v) for k, v in m.items()}
                          for n, m in results.items()})
    assert [c["verdict"] for c in claims] == [c.verdict for c in again] == [c.verdict for c in res["claims"]]
    for c in again:
        assert f"**{c.verdict}**" in md
    # quick horizons: circle 10 s (after the 8 s force onset), lines 8 s
    with np.load(out / "circle_robust_disturbed" / "trajectory.npz") as z:
        assert z["t"][-1] == pytest.approx(10.0)
    with np.load(out / "lines_adaptive" / "trajectory.npz") as z:
        assert z["t"][-1] == pytest.approx(8.0)
