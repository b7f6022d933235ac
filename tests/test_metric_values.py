"""Every scalar metric of ``run_metrics`` recomputed with plain NumPy from the saved trajectory
(issue "results users can trust").

The reference implementations below share no code with ``hyriso_jax.metrics``: the trapezoidal
rule is written out segment by segment over the valid save points, the obstacle distances are
recomputed from the saved q through the tip/point kinematics, the whole-body clearance from the
saved q by tests/clearance_reference.py (NumPy, from the conventions), and the saved e, x, xd are
checked against e = x − xd, x = h(q) and the paper's circle X_d(t).
"""

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from clearance_reference import np_distances, np_sampled_distances  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.kinematics import link_point  # noqa: E402
from hyriso_jax.metrics import run_metrics  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"
HORIZON, N_SAVE, TRANSIENT = 6.0, 601, 4.0


def np_trapz(y, t, mask):
    """∫ y dt by the trapezoidal rule over the segments whose two end points are both in mask."""
    total = 0.0
    for i in range(len(t) - 1):
        if mask[i] and mask[i + 1]:
            total += 0.5 * (y[i] + y[i + 1]) * (t[i + 1] - t[i])
    return total


def reference_metrics(tr, r=None, limits=None, transient=TRANSIENT):
    t = np.asarray(tr.t, dtype=float)
    valid = np.asarray(tr.valid, dtype=bool)
    e = np.asarray(tr.e)
    p = np.asarray(tr.p)
    en2 = np.array([float(np.dot(e[i], e[i])) if valid[i] else 0.0 for i in range(len(t))])
    dur = np_trapz(np.ones_like(t), t, valid)
    late = valid & (t >= transient)
    late_dur = np_trapz(np.ones_like(t), t, late)
    iv = np.flatnonzero(valid)
    out = {
        "rms_error": np.sqrt(np_trapz(en2, t, valid) / dur),
        "rms_error_after_transient": np.sqrt(np_trapz(en2, t, late) / late_dur),
        "max_error_after_transient": max(np.sqrt(en2[i]) for i in np.flatnonzero(late)),
        "final_error": np.sqrt(en2[iv[-1]]),
        "effort": np_trapz(np.array([float(np.dot(p[i], p[i])) if valid[i] else 0.0 for i in range(len(t))]), t, valid),
        "peak_abs_p": np.abs(p[valid]).max(axis=0),
        "min_singular_value_J": np.asarray(tr.sigma_min)[valid].min(),
    }
    if r is not None:
        d = np.asarray(tr.obstacle_distance)[valid]  # (T, points, obstacles)
        inside = np.zeros(len(t), bool)
        inside[valid] = (d < np.asarray(r)[None, None, :]).any(axis=(1, 2))
        out["min_obstacle_distance"] = d.min()
        out["time_inside_r"] = np_trapz(inside.astype(float), t, valid)
        out["collided"] = bool((d.min(axis=0) < np.asarray(r)[None, :]).any())
    if limits is not None:
        qmin, qmax, act = limits
        q = np.asarray(tr.q)[valid]
        over = np.maximum(np.maximum(q - qmax, qmin - q), 0.0)[:, act]
        out["joint_limit_violation"] = over.max() if over.size else 0.0
    return out


@pytest.fixture(scope="module")
def circle_run():
    rc = with_horizon(load_run(PAPER / "circle_adaptive.toml"), HORIZON, N_SAVE)
    sc = rc.scenario
    # monitored joint limits (not a subtask: they leave the dynamics unchanged) tight enough to be
    # violated by the run, on variables 0 and 2 only (the others unlimited)
    q0 = np.asarray(sc.q0)
    qmin = np.array([q0[0] - 0.05, -np.inf, q0[2] - 0.02, -np.inf])
    qmax = np.array([q0[0] + 0.05, np.inf, q0[2] + 0.02, np.inf])
    lim = hj.JointLimits(qmin, qmax)
    sc = eqx.tree_at(lambda s: s.limits, sc, lim, is_leaf=lambda x: x is None)
    tr = hj.simulate(sc, rc.solver)
    m = run_metrics(tr, sc)
    return sc, tr, m, (qmin, qmax, np.isfinite(qmin) & np.isfinite(qmax))


@pytest.fixture(scope="module")
def lines_run():
    rc = with_horizon(load_run(PAPER / "lines_adaptive.toml"), HORIZON, N_SAVE)
    sc = rc.scenario
    tr = hj.simulate(sc, rc.solver)
    return sc, tr


def _close(a, b, rtol=1e-10, atol=1e-13):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=rtol, atol=atol)


def test_circle_run_is_complete(circle_run):
    sc, tr, m, _ = circle_run
    assert int(tr.status) == 0
    assert np.asarray(tr.valid).all()
    t = np.asarray(tr.t)
    assert t.shape == (N_SAVE,) and t[0] == 0.0 and abs(t[-1] - HORIZON) < 1e-12
    np.testing.assert_allclose(np.diff(t), HORIZON / (N_SAVE - 1), rtol=1e-9)


def test_scalar_metrics_match_numpy(circle_run):
    sc, tr, m, limits = circle_run
    ref = reference_metrics(tr, limits=limits)
    for k in ("rms_error", "rms_error_after_transient", "max_error_after_transient", "final_error", "effort",
              "peak_abs_p", "min_singular_value_J", "joint_limit_violation"):
        _close(m[k], ref[k])
    # the transient window really changes the number (not all metrics equal by construction)
    assert float(m["rms_error_after_transient"]) < 0.5 * float(m["rms_error"])
    assert float(m["joint_limit_violation"]) > 0.0
    assert float(m["time_inside_r"]) == 0.0 and np.isinf(float(m["min_obstacle_distance"]))
    assert float(m["t_end"]) == pytest.approx(HORIZON)


def test_transient_argument(circle_run):
    sc, tr, m, _ = circle_run
    m2 = run_metrics(tr, sc, transient=2.0)
    ref = reference_metrics(tr, transient=2.0)
    _close(m2["rms_error_after_transient"], ref["rms_error_after_transient"])
    _close(m2["max_error_after_transient"], ref["max_error_after_transient"])
    # a run that ends before the transient window: undefined (NaN), not 0
    m3 = run_metrics(tr, sc, transient=HORIZON + 1.0)
    assert np.isnan(float(m3["rms_error_after_transient"])) and np.isnan(float(m3["max_error_after_transient"]))


def test_saved_error_is_tip_minus_reference(circle_run):
    sc, tr, m, _ = circle_run
    t, q, x, xd, e = (np.asarray(a) for a in (tr.t, tr.q, tr.x, tr.xd, tr.e))
    np.testing.assert_allclose(e, x - xd, rtol=0, atol=1e-13)
    h = np.stack([np.asarray(hj.tip_position(sc.plant, jnp.asarray(qi))) for qi in q[::25]])
    np.testing.assert_allclose(x[::25], h, rtol=0, atol=1e-12)
    # the paper's circle, x = −0.75 + 1.75 sin(πt/4), y = 2.5 + cos(πt/4)
    circ = np.stack([-0.75 + 1.75 * np.sin(np.pi * t / 4), 2.5 + np.cos(np.pi * t / 4)], -1)
    np.testing.assert_allclose(xd, circ, rtol=0, atol=1e-12)
    # and the run tracks it: the error at the end is small compared with the start
    assert np.linalg.norm(e[-1]) < 0.25 * np.linalg.norm(e[0])


def test_obstacle_metrics_match_numpy(lines_run):
    sc, tr = lines_run
    assert int(tr.status) == 0
    obst = sc.obstacles
    # the saved distances equal the point-to-centre distances recomputed from the saved q
    q = np.asarray(tr.q)
    d = np.asarray(tr.obstacle_distance)
    centers = np.asarray(obst.centers)
    for i in range(0, len(q), 60):
        pts = np.stack([np.asarray(link_point(sc.plant, jnp.asarray(q[i]), l, float(s)))
                        for l, s in zip(obst.links, np.asarray(obst.sigmas))])
        np.testing.assert_allclose(d[i], np.linalg.norm(pts[:, None, :] - centers[None], axis=-1), rtol=0, atol=1e-12)
    # with the paper's r = 0.3 and, to make "inside" happen within 6 s, r enlarged to just above
    # the run's closest approach of obstacle 0 (the obstacles are only monitored: same run)
    dmin0 = d[:, :, 0].min()
    for r in (np.asarray(obst.r), np.array([dmin0 + 0.02, 0.3])):
        sc_r = eqx.tree_at(lambda s: s.obstacles.r, sc, jnp.asarray(r))
        m = run_metrics(tr, sc_r)
        ref = reference_metrics(tr, r=r)
        for k in ("min_obstacle_distance", "time_inside_r", "rms_error", "effort"):
            _close(m[k], ref[k])
        assert bool(m["collided"]) == ref["collided"]
    assert ref["time_inside_r"] > 0.0 and ref["collided"]


def test_whole_body_metrics_match_numpy(lines_run):
    """The whole-body clearance of a simulated run (no subtask: the robot sweeps through the
    obstacles) from the saved q: sampled minima at every save point within their bound, refined
    ones at the closest save point of each link and obstacle; the three points are farther."""
    sc, tr = lines_run
    m = run_metrics(tr, sc)
    q = np.asarray(tr.q)
    centers, r = np.asarray(sc.obstacles.centers), np.asarray(sc.obstacles.r)
    n = 1001
    sampled = np_sampled_distances(sc.plant, q, centers, n)  # (T, links, obstacles)
    per_link = np.asarray(m["min_body_distance_per_link"])
    bound = np.asarray(sc.plant.lengths)[:, None] / (2 * (n - 1))
    assert np.all(sampled.min(axis=0) - per_link >= -1e-12)
    assert np.all(sampled.min(axis=0) - per_link <= bound + 1e-12)
    t_star = sampled.argmin(axis=0)
    exact = np.array([[np_distances(sc.plant, q[t_star[i, k]], [centers[k]])[i, 0] for k in range(len(centers))]
                      for i in range(sc.plant.structure.n_links)])
    np.testing.assert_allclose(per_link, exact, rtol=0, atol=1e-9)
    _close(m["min_body_distance"], exact.min(), atol=1e-9)
    _close(m["min_body_clearance"], (exact - r[None, :]).min(), atol=1e-9)
    assert bool(m["body_collided"]) == bool((exact < r[None, :]).any())
    assert float(m["min_body_distance"]) < float(m["min_obstacle_distance"])
