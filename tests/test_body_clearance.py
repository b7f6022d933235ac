"""Whole-body obstacle clearance (issue #23): ``kinematics.link_distances`` and the metrics
``min_body_distance``, ``min_body_distance_per_link``, ``min_body_clearance``, ``body_collided``
of ``run_metrics``, against the independent plain-NumPy computation of
tests/clearance_reference.py (dense sampling of every link rebuilt from q by the conventions,
with its error bound checked, then refined).  tests/test_metric_values.py checks the same on a
simulated run.

Cost: no closed-loop solve; trajectories are built by hand (``Trajectory`` is a plain pytree).
"""

import dataclasses
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from clearance_reference import N_SAMPLES, np_arc_point, np_distances, np_links, np_points, trial_configurations  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.kinematics import link_distances  # noqa: E402
from hyriso_jax.metrics import body_metrics, run_metrics  # noqa: E402
from hyriso_jax.simulation import Trajectory  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"


_dist = jax.jit(link_distances)


# --- link_distances ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper", "rsrrss"])
def test_link_distances_match_dense_sampling(name):
    """Random configurations, including straight soft links (θ = 0 exactly), nearly straight
    ones and bends of more than a turn, and random points: the library's exact distances lie
    within the sampling bound below the sampled ones and equal the refined ones."""
    robot = hj.paper_robot() if name == "paper" else hj.rsrrss_robot()
    s = robot.structure
    bend = [v for v in s.bend_var if v >= 0]
    rng = np.random.default_rng(1)
    worst = 0.0
    for trial, q in trial_configurations(rng, s.n_vars, bend, 12, 8.0):
        pts = rng.uniform(-3.5, 3.5, (3, 2))
        d = np.asarray(_dist(robot, jnp.asarray(q), jnp.asarray(pts)))
        sampled = np_distances(robot, q, pts, refine=False)
        bound = np.asarray(robot.lengths)[:, None] / (2 * (N_SAMPLES - 1))
        assert np.all(sampled - d >= -1e-12), (trial, q)
        assert np.all(sampled - d <= bound + 1e-12), (trial, q)
        np.testing.assert_allclose(d, np_distances(robot, q, pts), rtol=0, atol=1e-10)
        worst = max(worst, float(np.max(sampled - d)))
    assert worst > 1e-9  # the sampled minimum is really above the exact one somewhere


def test_straight_and_semicircular_soft_link_closed_form():
    """θ = 0 exactly: the perpendicular distance to the segment; θ = π: a point at the arc's
    centre is L/π from every arc point, and a point beyond the arc's end is nearest to its tip."""
    robot = hj.paper_robot()
    q = np.array([0.3, -0.2, 0.0, 0.0])  # links 3 and 4 straight, along φ = 0.1
    lk = np_links(robot.structure, np.asarray(robot.lengths), q)
    p, phi, _, L = lk[3]
    t, nrm = np.array([np.sin(phi), np.cos(phi)]), np.array([np.cos(phi), -np.sin(phi)])
    o = p + 0.4 * L * t + 0.123 * nrm
    d = np.asarray(_dist(robot, jnp.asarray(q), jnp.asarray([o])))
    assert d[3, 0] == pytest.approx(0.123, rel=0, abs=1e-13)
    q = np.array([0.3, -0.2, 0.0, np.pi])  # link 4 a half circle
    lk = np_links(robot.structure, np.asarray(robot.lengths), q)
    p, phi, th, L = lk[3]
    centre = p + (L / th) * np.array([np.cos(phi), -np.sin(phi)])
    beyond = np_arc_point(p, phi, th, L, 1.0) + 0.2 * (np_arc_point(p, phi, th, L, 1.0) - centre)
    d = np.asarray(_dist(robot, jnp.asarray(q), jnp.asarray([centre, beyond])))
    assert d[3, 0] == pytest.approx(L / np.pi, rel=1e-13)
    assert d[3, 1] == pytest.approx(0.2 * L / np.pi, rel=1e-12)


# --- run_metrics on hand-built trajectories --------------------------------------------------------


@pytest.fixture(scope="module")
def lines():
    """The paper's line-segment scenario (obstacles at (0.5, 1.5), (1.5, 1.5), r = 0.3; the
    avoidance points: bases of links 3 and 4, middle of link 4)."""
    return load_run(PAPER / "lines_adaptive.toml").scenario


def hand_trajectory(sc, qs, valid=None):
    """A Trajectory with the given q (T × n) and the three points' distances from NumPy."""
    qs = np.asarray(qs, float)
    T, n = qs.shape
    valid = np.ones(T, bool) if valid is None else np.asarray(valid)
    ob = sc.obstacles
    dist = np.stack([np.linalg.norm(np_points(sc.plant, q, ob.links, np.asarray(ob.sigmas))[:, None]
                                    - np.asarray(ob.centers)[None], axis=-1) for q in qs])
    nan = lambda a: np.where(valid.reshape((-1,) + (1,) * (a.ndim - 1)), a, np.nan)  # noqa: E731
    z = lambda *s: jnp.zeros((T, *s))  # noqa: E731
    return Trajectory(t=jnp.linspace(0.0, 1.0, T), q=jnp.asarray(nan(qs)), qd=z(n), controller_state=None,
                      x=z(2), xd=z(2), e=z(2), p=z(n), s=z(n), sigma_min=jnp.ones(T), pinv_damping=z(),
                      obstacle_distance=jnp.asarray(nan(dist)), valid=jnp.asarray(valid), status=jnp.asarray(0),
                      t_end=jnp.asarray(1.0), n_steps=jnp.asarray(T), n_rejected=jnp.asarray(0))


def bent_arc_case(sc):
    """q(t) bending soft link 4 from straight (θ = 0 exactly at t = 0) to θ = 1.5, and one
    obstacle placed 0.1 m outside link 4's final arc at σ = 0.85, where none of the three
    points is (r = 0.2)."""
    robot = sc.plant
    T = 21
    qs = np.zeros((T, 4))
    qs[:, 3] = np.linspace(0.0, 1.5, T)
    lk = np_links(robot.structure, np.asarray(robot.lengths), qs[-1])
    p, phi, th, L = lk[3]
    centre = p + (L / th) * np.array([np.cos(phi), -np.sin(phi)])
    at = np_arc_point(p, phi, th, L, 0.85)
    o = at + 0.1 * (at - centre) / np.linalg.norm(at - centre)
    obst = hj.ObstacleAvoidance([o], 0.2, 0.5, [(int(l), float(s)) for l, s in zip(sc.obstacles.links, np.asarray(sc.obstacles.sigmas))])
    return dataclasses.replace(sc, obstacles=obst), qs, o


def test_bent_arc_nearer_than_the_three_points(lines):
    """The three points stay clear of r, the arc between them does not: collided is False,
    body_collided True; every whole-body metric equals the NumPy one."""
    sc, qs, o = bent_arc_case(lines)
    valid = np.ones(len(qs), bool)
    valid[-3:] = False  # q is NaN there: ignored (else every minimum would be NaN)
    tr = hand_trajectory(sc, qs, valid)
    m = run_metrics(tr, sc)
    ref = np.stack([np_distances(sc.plant, q, [o]) for q in qs[valid]])  # (T, links, 1)
    three = np.asarray(tr.obstacle_distance)[valid]
    assert three.min() > 0.2 and not bool(m["collided"])
    np.testing.assert_allclose(np.asarray(m["min_body_distance_per_link"]), ref.min(axis=0), rtol=0, atol=1e-10)
    assert float(m["min_body_distance"]) == pytest.approx(ref.min(), abs=1e-10)
    assert float(m["min_body_clearance"]) == pytest.approx(ref.min() - 0.2, abs=1e-10)
    assert ref.min() < 0.2 and bool(m["body_collided"])
    assert float(m["min_body_distance"]) <= float(m["min_obstacle_distance"])
    # the final pose alone: 0.1 m from the obstacle, its three points still clear
    last = run_metrics(hand_trajectory(sc, qs[-1:]), sc)
    assert float(last["min_body_distance"]) == pytest.approx(0.1, abs=1e-12)
    assert float(last["min_obstacle_distance"]) > 0.2 and bool(last["body_collided"]) and not bool(last["collided"])


def test_rigid_link_without_avoidance_points_collides(lines):
    """The three points sit on the soft links only: a rigid link sweeping through an obstacle is
    a collision only for the whole-body metric.  Straight soft links (θ = 0 exactly)."""
    sc = lines
    T = 33
    qs = np.zeros((T, 4))
    qs[:, 0] = np.linspace(-0.2, 0.6, T)  # link 1 turns from −0.2 to 0.6 rad (through 0.3 at t[20])
    qs[:, 1] = -qs[:, 0]  # link 2 keeps pointing up, the rest of the robot above link 1's tip
    # obstacle 0 moved onto link 1's sweep, 0.5 m from the base along φ = 0.3
    r = np.asarray(sc.obstacles.r)
    centers = np.array([[0.5 * np.sin(0.3), 0.5 * np.cos(0.3)], [1.5, 1.5]])
    sc = eqx.tree_at(lambda s: s.obstacles.centers, sc, jnp.asarray(centers))
    tr = hand_trajectory(sc, qs)
    m = run_metrics(tr, sc)
    ref = np.stack([np_distances(sc.plant, q, centers) for q in qs])
    assert not bool(m["collided"]) and float(m["min_obstacle_distance"]) > r.max()
    assert bool(m["body_collided"]) and float(m["min_body_clearance"]) < 0
    np.testing.assert_allclose(np.asarray(m["min_body_distance_per_link"]), ref.min(axis=0), rtol=0, atol=1e-10)
    assert float(m["min_body_distance"]) == pytest.approx(0.0, abs=1e-12)  # q₀ = 0.3 is a save point
    np.testing.assert_allclose(float(m["min_body_clearance"]), (ref.min(axis=0) - r[None, :]).min(), rtol=0, atol=1e-10)


def test_no_obstacles_and_vmap_over_plants(lines):
    """Without obstacles: inf / inf / False.  vmapped over plants with different link lengths
    (as in a sweep) each sample gets its own plant's distances."""
    sc, qs, o = bent_arc_case(lines)
    tr = hand_trajectory(sc, qs)
    none = body_metrics(tr, dataclasses.replace(sc, obstacles=None))
    assert np.isinf(float(none["min_body_distance"])) and np.isinf(float(none["min_body_clearance"]))
    assert not bool(none["body_collided"])
    scales = (1.0, 1.1)
    plants = [eqx.tree_at(lambda r: r.lengths, sc.plant, sc.plant.lengths * f) for f in scales]
    scs = [dataclasses.replace(sc, plant=p) for p in plants]
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    m = jax.jit(jax.vmap(body_metrics))(stack([tr, tr]), stack(scs))
    for i, p in enumerate(plants):
        ref = np.stack([np_distances(p, q, [o]) for q in qs]).min(axis=0)
        np.testing.assert_allclose(np.asarray(m["min_body_distance_per_link"][i]), ref, rtol=0, atol=1e-10)
    assert float(m["min_body_distance"][1]) > float(m["min_body_distance"][0])
