"""Run configurations (hyriso_jax.config.load_run): the paper's files load with the paper's numbers,
and malformed files give a ConfigError that names the file and the field.  Nothing is simulated."""

import jax

jax.config.update("jax_enable_x64", True)

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax.config import CONTROLLERS, ConfigError, controller_kind, load_run  # noqa: E402
from hyriso_jax.controllers import AdaptiveController, RobustController  # noqa: E402
from hyriso_jax.references import Circle, Waypoints  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402
from hyriso_jax.subtasks import ObstacleAvoidance  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
PAPER_RUNS = sorted(p for p in CONFIGS.glob("*.toml") if not p.name.startswith("_"))
Q0 = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])


# --- a tiny TOML writer, so that every variant is a complete file (no `base`) ----------------------


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(data: dict) -> str:
    top = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [f"\n[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
              for k, v in data.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables) + "\n"


def circle_run():
    return {
        "name": "variant",
        "robot": "paper_2R2S",
        "horizon": 24.0,
        "q0": ["-pi/16", "-pi/6", "pi/5", "pi/3"],
        "reference": {"kind": "paper_circle"},
        "controller": {"kind": "adaptive", "lam": 18.0, "ks": 1.0, "gamma": 2.75, "rho": 8.0, "eps": 0.1, "theta0": 0.05},
        "solver": {"rtol": 1e-6, "atol": 1e-8, "n_save": 2401},
    }


def lines_run():
    d = circle_run()
    d["horizon"] = 45.0
    d["reference"] = {"kind": "paper_lines"}
    d["obstacles"] = {"centers": [[0.5, 1.5], [1.5, 1.5]], "r": 0.3, "R": 0.7,
                      "points": [{"link": 3, "sigma": 0.0}, {"link": 4, "sigma": 0.0}, {"link": 4, "sigma": 0.5}],
                      "subtask": True}
    return d


def write(tmp_path, data, name="variant.toml"):
    path = tmp_path / name
    path.write_text(to_toml(data))
    return path


def load_error(tmp_path, data) -> str:
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as exc:
        load_run(path)
    msg = str(exc.value)
    assert str(path) in msg  # the file is named
    return msg


# --- the paper's runs ---------------------------------------------------------------------------------


def test_there_are_eight_paper_runs():
    assert {p.stem for p in PAPER_RUNS} == {
        "circle_adaptive", "circle_robust", "circle_adaptive_disturbed", "circle_robust_disturbed",
        "lines_adaptive", "lines_robust", "lines_adaptive_subtask", "lines_robust_subtask"}


@pytest.mark.parametrize("path", PAPER_RUNS, ids=lambda p: p.stem)
def test_paper_run_loads_with_paper_numbers(path):
    rc = load_run(path)
    sc = rc.scenario
    name = path.stem
    assert rc.name == name
    kind = "robust" if "robust" in name else "adaptive"
    assert controller_kind(sc.controller) == kind and isinstance(sc.controller, CONTROLLERS[kind][0])
    # Sec. V-A: Λ = 18I (adaptive) / 12I (robust), K_s = I, Γ = 2.75, ρ = 8, ε = 0.1, Θ₀ = 0.05·1, q(0)
    # (the files list every gain; each law keeps its own: Γ the adaptive one, ρ and ε the robust one)
    np.testing.assert_array_equal(np.asarray(sc.controller.lam), (18.0 if kind == "adaptive" else 12.0) * np.eye(2))
    np.testing.assert_array_equal(np.asarray(sc.controller.ks), np.ones(4))
    if kind == "adaptive":
        assert isinstance(sc.controller, AdaptiveController)
        np.testing.assert_array_equal(np.asarray(sc.controller.gamma), 2.75 * np.eye(13))
        assert not hasattr(sc.controller, "rho") and not hasattr(sc.controller, "eps")
    else:
        assert isinstance(sc.controller, RobustController)
        assert float(sc.controller.rho) == 8.0 and float(sc.controller.eps) == 0.1
        assert not hasattr(sc.controller, "gamma")
    np.testing.assert_array_equal(np.asarray(sc.controller.theta0), np.full(13, 0.05))
    np.testing.assert_allclose(np.asarray(sc.q0), Q0, rtol=1e-15)
    np.testing.assert_array_equal(np.asarray(sc.qd0), np.zeros(4))
    assert sc.plant.name == "paper_2R2S"
    if name.startswith("circle"):
        assert isinstance(sc.reference, Circle)
        np.testing.assert_allclose(np.asarray(sc.reference.center), [-0.75, 2.5])
        np.testing.assert_allclose(np.asarray(sc.reference.radii), [1.75, 1.0])
        np.testing.assert_allclose(float(sc.reference.omega), 0.25 * np.pi)
        assert sc.obstacles is None and sc.subtasks == ()
    else:
        assert isinstance(sc.reference, Waypoints)
        np.testing.assert_array_equal(np.asarray(sc.reference.times), [0.0, 2.0, 5.75, 17.0, 27.0, 32.0, 37.0, 39.5])
        ob = sc.obstacles
        assert isinstance(ob, ObstacleAvoidance)
        np.testing.assert_array_equal(np.asarray(ob.centers), [[0.5, 1.5], [1.5, 1.5]])
        np.testing.assert_array_equal(np.asarray(ob.r), [0.3, 0.3])
        np.testing.assert_array_equal(np.asarray(ob.R), [0.7, 0.7])
        assert ob.links == (2, 3, 3)  # links counted from 1 in the file
        np.testing.assert_array_equal(np.asarray(ob.sigmas), [0.0, 0.0, 0.5])
        assert sc.subtasks == ((ob,) if name.endswith("_subtask") else ())
    if name.endswith("_disturbed"):
        # F = [−2, 1] N from t = 8 s
        np.testing.assert_array_equal(np.asarray(sc.disturbance.force), [-2.0, 1.0])
        assert float(sc.disturbance.onset) == 8.0
    else:
        assert sc.disturbance is None


def test_with_horizon_changes_only_horizon_and_grid():
    rc = load_run(CONFIGS / "circle_adaptive.toml")
    short = with_horizon(rc, 2.5, 101)
    assert float(short.scenario.t1) == 2.5 and short.solver.n_save == 101
    assert short.solver.rtol == rc.solver.rtol and short.name == rc.name
    assert float(rc.scenario.t1) == 24.0 and rc.solver.n_save == 2401  # the original is untouched


# --- variants -------------------------------------------------------------------------------------------


def test_full_variant_loads(tmp_path):
    """The writer produces valid files (so the error tests below fail for their one reason)."""
    rc = load_run(write(tmp_path, lines_run()))
    assert rc.name == "variant" and len(rc.scenario.subtasks) == 1
    assert controller_kind(load_run(write(tmp_path, circle_run(), "c.toml")).scenario.controller) == "adaptive"


def test_unknown_controller_kind(tmp_path):
    d = circle_run()
    d["controller"]["kind"] = "pid"
    msg = load_error(tmp_path, d)
    assert "controller.kind" in msg and "'pid'" in msg and "adaptive" in msg and "robust" in msg


@pytest.mark.parametrize("kind", ["adaptive", "robust"])
@pytest.mark.parametrize("field, value, why", [("lam", -1.0, "must be > 0"), ("ks", 0.0, "must be > 0"),
                                               ("gamma", -2.75, "must be > 0"), ("eps", -0.1, "must be > 0"),
                                               ("rho", -8.0, "expected a finite number >= 0")])
def test_negative_gain(tmp_path, kind, field, value, why):
    """Every gain of the paper's list is validated, also one the controller kind does not use."""
    d = circle_run()
    d["controller"]["kind"] = kind
    d["controller"][field] = value
    msg = load_error(tmp_path, d)
    assert f"controller.{field}" in msg and why in msg


def test_unused_paper_gains_are_ignored_but_adaptation_gains_are_not(tmp_path):
    """gamma on a robust controller and rho/eps on an adaptive one are accepted (the paper's
    files list them all) and ignored; adaptation_gains on a non-adaptive controller is an error."""
    d = circle_run()
    d["controller"]["kind"] = "robust"
    ctrl = load_run(write(tmp_path, d, "robust.toml")).scenario.controller
    assert isinstance(ctrl, RobustController) and not hasattr(ctrl, "gamma")
    assert float(ctrl.rho) == 8.0 and float(ctrl.eps) == 0.1
    d["controller"]["adaptation_gains"] = [2.0, 2.0, 0.1, 0.1]
    msg = load_error(tmp_path, d)
    assert "controller.adaptation_gains" in msg and "only the adaptive controller" in msg
    d["controller"]["kind"] = "adaptive"
    ctrl = load_run(write(tmp_path, d, "adaptive.toml")).scenario.controller
    np.testing.assert_array_equal(np.asarray(ctrl.adaptation_gains), [2.0, 2.0, 0.1, 0.1])


def test_negative_gain_vector_entry(tmp_path):
    d = circle_run()
    d["controller"]["ks"] = [1.0, 1.0, -1.0, 1.0]
    assert "controller.ks" in load_error(tmp_path, d)


@pytest.mark.parametrize("r, R", [(0.7, 0.7), (0.9, 0.7), (0.0, 0.7)])
def test_obstacle_r_not_below_R(tmp_path, r, R):
    d = lines_run()
    d["obstacles"]["r"], d["obstacles"]["R"] = r, R
    msg = load_error(tmp_path, d)
    assert "obstacles" in msg and "0 < r < R" in msg


def test_unknown_top_level_key(tmp_path):
    d = circle_run()
    d["horizn"] = 10.0
    msg = load_error(tmp_path, d)
    assert "unknown key(s) ['horizn']" in msg and "horizon" in msg  # names it and lists the allowed keys


def test_unknown_controller_key(tmp_path):
    d = circle_run()
    d["controller"]["gain"] = 3.0
    msg = load_error(tmp_path, d)
    assert "controller: unknown key(s) ['gain']" in msg


def test_unknown_obstacle_point_key(tmp_path):
    d = lines_run()
    d["obstacles"]["points"][1] = {"link": 4, "s": 0.0}
    msg = load_error(tmp_path, d)
    assert "obstacles.points[1]" in msg and "'s'" in msg


@pytest.mark.parametrize("n", [3, 5])
def test_q0_wrong_length(tmp_path, n):
    d = circle_run()
    d["q0"] = [0.1] * n
    msg = load_error(tmp_path, d)
    assert "q0" in msg and f"expected 4 numbers, got {n}" in msg


def test_q0_bad_expression(tmp_path):
    d = circle_run()
    d["q0"] = ["-pi/16", "-pi/", "pi/5", "pi/3"]
    msg = load_error(tmp_path, d)
    assert "q0[1]" in msg and "'-pi/'" in msg


def test_waypoints_decreasing_times(tmp_path):
    d = circle_run()
    d["reference"] = {"kind": "waypoints", "times": [0.0, 3.0, 2.0], "points": [[0.0, 3.0], [0.5, 3.0], [1.0, 2.0]]}
    msg = load_error(tmp_path, d)
    assert "reference.times" in msg and "strictly increasing" in msg


def test_waypoints_length_mismatch(tmp_path):
    d = circle_run()
    d["reference"] = {"kind": "waypoints", "times": [0.0, 3.0], "points": [[0.0, 3.0], [0.5, 3.0], [1.0, 2.0]]}
    assert "same (non-zero) length" in load_error(tmp_path, d)


def test_unknown_solver_name(tmp_path):
    d = circle_run()
    d["solver"]["solver"] = "euler"
    msg = load_error(tmp_path, d)
    assert "solver.solver" in msg and "'euler'" in msg and "tsit5" in msg


def test_invalid_solver_tolerance(tmp_path):
    d = circle_run()
    d["solver"]["rtol"] = -1e-6
    msg = load_error(tmp_path, d)
    assert "solver" in msg and "rtol" in msg


def test_missing_required_section(tmp_path):
    d = circle_run()
    del d["controller"]
    assert "missing required key(s) ['controller']" in load_error(tmp_path, d)


@pytest.mark.parametrize("horizon", [0.0, -1.0, "inf"])
def test_non_positive_horizon(tmp_path, horizon):
    d = circle_run()
    d["horizon"] = horizon
    assert "horizon: expected a finite number > 0" in load_error(tmp_path, d)


def test_unknown_robot(tmp_path):
    d = circle_run()
    d["robot"] = "paper_3R3S"
    msg = load_error(tmp_path, d)
    assert "robot" in msg and "'paper_3R3S'" in msg


def test_obstacle_point_link_out_of_range(tmp_path):
    d = lines_run()
    d["obstacles"]["points"][0] = {"link": 5, "sigma": 0.0}
    msg = load_error(tmp_path, d)
    assert "obstacles.points[0].link" in msg and "from 1 to 4" in msg


def test_circular_base(tmp_path):
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ConfigError, match="circular"):
        load_run(tmp_path / "a.toml")


def test_base_is_merged_key_by_key(tmp_path):
    """A variant on top of the paper's _lines.toml overrides one key of a table and keeps the rest."""
    text = f'base = "{(CONFIGS / "_lines.toml").as_posix()}"\nname = "merged"\n' + to_toml(
        {"controller": {"kind": "robust"}, "obstacles": {"subtask": True, "R": 0.9}})
    path = tmp_path / "merged.toml"
    path.write_text(text)
    sc = load_run(path).scenario
    np.testing.assert_array_equal(np.asarray(sc.obstacles.R), [0.9, 0.9])
    np.testing.assert_array_equal(np.asarray(sc.obstacles.r), [0.3, 0.3])  # kept from the base
    assert isinstance(sc.controller, RobustController) and len(sc.subtasks) == 1


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_run(tmp_path / "nope.toml")


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


# --- joint limits and nested bases ------------------------------------------------------------------


def _with_limits(**kw):
    d = circle_run()
    d["joint_limits"] = {"q_min": ["-inf", "-inf", 0.0, "-inf"], "q_max": ["inf", "inf", 1.6, "inf"], **kw}
    return d


def test_joint_limits_load(tmp_path):
    sc = load_run(write(tmp_path, _with_limits(subtask=True))).scenario
    assert sc.limits.active == (False, False, True, False)
    np.testing.assert_array_equal(np.asarray(sc.limits.q_min)[2], 0.0)
    np.testing.assert_array_equal(np.asarray(sc.limits.q_max)[2], 1.6)
    assert sc.subtasks == (sc.limits,)
    sc = load_run(write(tmp_path, _with_limits(subtask=False), "off.toml")).scenario
    assert sc.subtasks == () and sc.limits is not None  # monitored only


def test_joint_limits_inverted(tmp_path):
    d = _with_limits()
    d["joint_limits"]["q_min"][2] = 2.0
    msg = load_error(tmp_path, d)
    assert "joint_limits" in msg and "q_min < q_max" in msg


def test_obstacles_subtask_must_be_bool(tmp_path):
    d = lines_run()
    d["obstacles"]["subtask"] = "no"
    assert "obstacles.subtask: expected true or false" in load_error(tmp_path, d)


def test_joint_limits_subtask_must_be_bool(tmp_path):
    """Like obstacles.subtask, a non-boolean joint_limits.subtask must be rejected — not read as
    truthy (the string "no" would switch the subtask ON)."""
    d = _with_limits(subtask="no")
    msg = load_error(tmp_path, d)
    assert "joint_limits.subtask" in msg


def test_nested_base_resolved_relative_to_its_own_file(tmp_path):
    """A variant elsewhere whose base is a paper run: that run's own ``base = "_circle.toml"`` is
    relative to configs/paper (the file that names it), not to the variant's folder."""
    path = tmp_path / "variant.toml"
    path.write_text(f'base = "{(CONFIGS / "circle_adaptive.toml").as_posix()}"\nname = "nested"\nhorizon = 5.0\n')
    rc = load_run(path)
    assert rc.name == "nested" and float(rc.scenario.t1) == 5.0
    assert isinstance(rc.scenario.controller, AdaptiveController) and isinstance(rc.scenario.reference, Circle)
