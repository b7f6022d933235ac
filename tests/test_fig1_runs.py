"""The packaged closed-loop configs of the Fig. 1 designs with arc mass (``configs/fig1``).

Every config loads with its design and controller, its start is on the reference (the tip at q0
on X_d(0)), the task stays within reach of the arm, and two of them (one per design; adaptive
and robust) run a short closed loop that tracks: status success, finite, the error small.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.builtin_robots import configs_dir  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.runner import execute, with_horizon  # noqa: E402

DESIGNS = {"RSRRSS_arc": 9, "RRRRSS_arc": 6}  # name: α
TASKS = ("circle", "lines")
CONTROLLERS = {"adaptive": hj.AdaptiveController, "robust": hj.RobustController}
RUNS = [f"{d}_{t}_{c}" for d in DESIGNS for t in TASKS for c in CONTROLLERS]


def test_the_fig1_folder_holds_exactly_these_runs():
    runs = {p.stem for p in (configs_dir() / "fig1").glob("*.toml") if not p.stem.startswith("_")}
    assert runs == set(RUNS)


@pytest.mark.parametrize("name", RUNS)
def test_fig1_run_loads(name):
    rc = load_run(f"fig1/{name}")
    design, task, ctrl = name.rsplit("_", 2)
    sc = rc.scenario
    assert rc.name == name
    assert sc.plant.structure.name == design and sc.plant.n_vars == DESIGNS[design]
    assert sc.plant.structure.arc_links == tuple(i for i, k in enumerate(sc.plant.structure.kinds) if k == "soft")
    assert isinstance(sc.controller, CONTROLLERS[ctrl])
    assert isinstance(sc.reference, hj.Circle if task == "circle" else hj.Waypoints)
    # the start is on the reference, and the whole task within 80 % of the arm's reach
    np.testing.assert_allclose(np.asarray(hj.tip_position(sc.plant, sc.q0)), np.asarray(sc.reference(0.0)), atol=1e-3)
    t = jnp.linspace(0.0, float(sc.t1), 401)
    reach = float(np.sum(np.asarray(sc.plant.lengths)))
    assert np.max(np.linalg.norm(np.asarray(jax.vmap(sc.reference)(t)), axis=1)) < 0.8 * reach


@pytest.mark.parametrize("name", ["RSRRSS_arc_circle_adaptive", "RRRRSS_arc_lines_robust"])
def test_fig1_run_tracks(name):
    """1.5 s of the closed loop: it succeeds and the tip stays within 10 cm of the reference,
    which itself moves 0.35-0.9 m in that time (the full runs: 0.2-5 cm after the transient)."""
    res = execute(with_horizon(load_run(f"fig1/{name}"), 1.5, 31))
    traj = res.trajectory
    assert res.metrics["status_name"] == "success", res.metrics
    assert np.all(np.isfinite(np.asarray(traj.q)))
    err = np.linalg.norm(np.asarray(traj.e), axis=-1)
    assert np.max(err) < 0.1, err
