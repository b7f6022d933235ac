"""Whole-body clearance of spatial robots: ``spatial_kinematics.link_distances`` against dense
sampling of every link rebuilt by the product of exponentials (tests/spatial_reference.py, no
library code), the planar special case, and the spatial metrics of ``run_metrics``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import spatial_reference as ref
from clearance_reference import trial_configurations
from test_spatial import _LINKS, _MEE, ROBOT

import hyriso_jax as hj
from hyriso_jax import kinematics as pkin
from hyriso_jax import spatial_kinematics as sk
from hyriso_jax.spatial_robot import planar_variables, spatial_from_planar

_dist = jax.jit(sk.link_distances)
_CHAIN = ref.make_chain(_LINKS, _MEE)
N_SAMPLES = 2001


def test_distances_match_dense_sampling():
    """Random configurations (straight soft links exactly, nearly straight ones, bends beyond a
    half turn) and random points: the exact distance lies below the sampled minimum by at most
    the sampling bound L/(2(n − 1)) (the distance is 1-Lipschitz in arc length), never above."""
    rng = np.random.default_rng(3)
    bend = [k for pair in ROBOT.structure.bend_var for k in pair if k >= 0]
    worst = 0.0
    for trial, q in trial_configurations(rng, ROBOT.n_vars, bend, 8, 4.0):
        pts = rng.uniform(-2.0, 2.0, (4, 3))
        d = np.asarray(_dist(ROBOT, jnp.asarray(q), jnp.asarray(pts)))
        samples = ref.link_samples(_CHAIN, q, N_SAMPLES)
        sampled = np.stack([np.min(np.linalg.norm(s[:, None, :] - pts[None], axis=-1), axis=0) for s in samples])
        bound = np.array([ln["length"] for ln in _LINKS])[:, None] / (2 * (N_SAMPLES - 1))
        assert np.all(sampled - d >= -1e-12), (trial, q)
        assert np.all(sampled - d <= bound + 1e-12), (trial, q)
        worst = max(worst, float(np.max(sampled - d)))
    assert worst > 1e-9  # the sampled minimum is really above the exact one somewhere


def test_planar_special_case_with_an_offset_from_the_plane():
    """The paper robot as a spatial one (its plane is x–z): for points offset by h from the
    plane the distance is √(d_planar² + h²), d_planar the planar model's exact distance."""
    planar = hj.paper_robot()
    spatial = spatial_from_planar(planar)
    idx = np.array(planar_variables(spatial.structure))
    rng = np.random.default_rng(5)
    for trial in range(4):
        qp = rng.uniform(-1.5, 1.5, planar.n_vars)
        if trial == 0:
            qp[2:] = 0.0
        qs = np.zeros(spatial.n_vars)
        qs[idx] = qp
        pts2 = rng.uniform(-2.5, 2.5, (5, 2))
        h = rng.uniform(-0.5, 0.5, 5)
        pts3 = np.stack([pts2[:, 0], h, pts2[:, 1]], -1)  # planar (x, y) = spatial (x, z)
        dp = np.asarray(jax.jit(pkin.link_distances)(planar, jnp.asarray(qp), jnp.asarray(pts2)))
        ds = np.asarray(_dist(spatial, jnp.asarray(qs), jnp.asarray(pts3)))
        np.testing.assert_allclose(ds, np.sqrt(dp**2 + h[None] ** 2), rtol=1e-12, atol=1e-12)


def test_run_metrics_whole_body_on_a_spatial_trajectory():
    """body_metrics on a hand-built spatial trajectory: the minimum over time and links of the
    sampled distances, within the sampling bound, and body_collided from it."""
    from hyriso_jax.metrics import body_metrics
    from hyriso_jax.simulation import Trajectory

    rng = np.random.default_rng(11)
    T, n = 5, ROBOT.n_vars
    qs = rng.uniform(-0.8, 0.8, (T, n))
    centre = np.array([[0.3, 0.2, 1.0]])
    samples = [ref.link_samples(_CHAIN, q, N_SAMPLES) for q in qs]
    sampled = min(float(np.min(np.linalg.norm(s - centre, axis=-1))) for per in samples for s in per)
    r = sampled + 0.01  # just outside the body: a collision
    obstacles = hj.ObstacleAvoidance(centre, r, r + 0.2, [(0, 0.5)])
    sc = hj.Scenario(plant=ROBOT, controller=hj.ExactController(ROBOT), reference=hj.SetPoint(jnp.zeros(3)),
                     q0=jnp.asarray(qs[0]), qd0=jnp.zeros(n), t1=jnp.asarray(1.0), obstacles=obstacles)
    z = lambda *s: jnp.zeros((T, *s))  # noqa: E731
    traj = Trajectory(t=jnp.linspace(0.0, 1.0, T), q=jnp.asarray(qs), qd=z(n), controller_state=None, x=z(3), xd=z(3),
                      e=z(3), p=z(n), s=z(n), sigma_min=jnp.ones(T), pinv_damping=z(), obstacle_distance=z(1, 1),
                      valid=jnp.ones(T, bool), status=jnp.asarray(0), t_end=jnp.asarray(1.0), n_steps=jnp.asarray(T),
                      n_rejected=jnp.asarray(0))
    m = body_metrics(traj, sc)
    assert 0.0 <= sampled - float(m["min_body_distance"]) <= max(ln["length"] for ln in _LINKS) / (2 * (N_SAMPLES - 1))
    assert bool(m["body_collided"]) and float(m["min_body_clearance"]) == pytest.approx(float(m["min_body_distance"]) - r)
    assert m["min_body_distance_per_link"].shape == (len(_LINKS), 1)
