"""Null-space subtasks (Sec. IV): potentials against the paper's formulas, ψ = −∇f against finite
differences, behaviour at and inside the poles (d = r, q = q_min/q_max)."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.subtasks import JointLimits, ObstacleAvoidance, null_space_velocity, subtask_potential  # noqa: E402

ROBOT = hj.paper_robot()
# Sec. V-B-2: X1, X2, r = 0.3, R = 0.7; base of soft link 1, base and mid-point of soft link 2
# (0-based link indices in the Python API)
CENTERS = np.array([[0.5, 1.5], [1.5, 1.5]])
r, R = 0.3, 0.7
POINTS = [(2, 0.0), (3, 0.0), (3, 0.5)]
OBST = ObstacleAvoidance(CENTERS, r, R, POINTS)


@eqx.filter_jit
def f_and_psi(subtasks, q):
    return subtask_potential(subtasks, ROBOT, q), null_space_velocity(subtasks, ROBOT, q)


@eqx.filter_jit
def potential(subtasks, q):
    return subtask_potential(subtasks, ROBOT, q)


_points = jax.jit(jax.vmap(lambda q: hj.link_points(ROBOT, q, (2, 3, 3), jnp.array([0.0, 0.0, 0.5]))))
_mid_point = jax.jit(lambda q: hj.link_point(ROBOT, q, 3, 0.5))  # mid-point of the last soft link
_library_distances = eqx.filter_jit(lambda oa, q: oa.distances(ROBOT, q))


@jax.jit
def _distance_along(q, c, direction):
    """Distance of the mid-point of the last link to c, and its derivative along ``direction``."""
    return jax.jvp(lambda q_: jnp.linalg.norm(_mid_point(q_) - c), (q,), (direction,))


def distances(q):
    """(p, m) distances of the monitored points to the obstacle centres, from hj.link_points."""
    pts = np.asarray(_points(jnp.atleast_2d(q)))[0]
    return np.linalg.norm(pts[:, None, :] - CENTERS[None], axis=-1)


def paper_obstacle_potential(d):
    """Σ (min{0, (d² − R²)/(d² − r²)})², the paper's formula."""
    return np.sum(np.minimum(0.0, (d**2 - R**2) / (d**2 - r**2)) ** 2)


def central_gradient(fn, q, h=1e-6):
    q = np.asarray(q, dtype=float)
    g = np.zeros_like(q)
    for i in range(q.size):
        dq = np.zeros_like(q)
        dq[i] = h
        g[i] = (float(fn(jnp.asarray(q + dq))) - float(fn(jnp.asarray(q - dq)))) / (2 * h)
    return g


@pytest.fixture(scope="module")
def active_states():
    """Seeded random states with at least one point strictly between r and R (and every point with
    d² − r² ≥ 0.05, far from the pole, so the paper's formula is the reference)."""
    rng = np.random.default_rng(7)
    q = rng.uniform([-1.5, -2.0, -2.5, -2.5], [1.5, 2.0, 2.5, 2.5], (4000, 4))
    pts = np.asarray(_points(jnp.asarray(q)))
    d = np.linalg.norm(pts[:, :, None, :] - CENTERS[None, None], axis=-1)  # (N, p, m)
    some_between = np.any((d > r) & (d < R), axis=(1, 2))
    far_from_pole = np.all(d**2 - r**2 >= 0.05, axis=(1, 2))
    sel = np.flatnonzero(some_between & far_from_pole)
    assert sel.size >= 6
    return q[sel[:6]]


@pytest.fixture(scope="module")
def free_state():
    """A state with every point farther than R from both obstacles."""
    rng = np.random.default_rng(3)
    for _ in range(100):
        q = rng.uniform(-1.5, 1.5, 4)
        if np.all(distances(q) > R + 0.05):
            return q
    raise AssertionError("no free state found")


# --- obstacle avoidance ------------------------------------------------------------------------


def test_obstacle_distances_match_link_points(active_states):
    for q in active_states:
        np.testing.assert_allclose(np.asarray(_library_distances(OBST, jnp.asarray(q))), distances(q), rtol=1e-12)


def test_obstacle_potential_matches_paper_formula(active_states):
    for q in active_states:
        f_paper = paper_obstacle_potential(distances(q))
        assert f_paper > 0
        np.testing.assert_allclose(float(potential((OBST,), jnp.asarray(q))), f_paper, rtol=1e-4)


def test_obstacle_psi_is_minus_fd_gradient(active_states):
    for q in active_states:
        _, psi = f_and_psi((OBST,), jnp.asarray(q))
        g = central_gradient(lambda q_: potential((OBST,), q_), q)
        assert np.linalg.norm(g) > 1e-3  # the subtask is active
        np.testing.assert_allclose(np.asarray(psi), -g, rtol=1e-6, atol=1e-8 * np.linalg.norm(g))


def test_obstacle_potential_zero_outside_R(free_state):
    f, psi = f_and_psi((OBST,), jnp.asarray(free_state))
    assert float(f) == 0.0
    np.testing.assert_array_equal(np.asarray(psi), np.zeros(4))


def test_weight_scales_potential_and_psi(active_states):
    q = jnp.asarray(active_states[0])
    heavy = ObstacleAvoidance(CENTERS, r, R, POINTS, weight=3.5)
    f1, psi1 = f_and_psi((OBST,), q)
    f3, psi3 = f_and_psi((heavy,), q)
    np.testing.assert_allclose(float(f3), 3.5 * float(f1), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(psi3), 3.5 * np.asarray(psi1), rtol=1e-12)


def _obstacle_at(q, gap, points=None):
    """An obstacle whose centre lies at distance ``gap`` from the mid-point of the last link."""
    p = np.asarray(_mid_point(jnp.asarray(q)))
    n = np.array([0.6, 0.8])  # any unit vector
    return ObstacleAvoidance(p + gap * n, r, R, points if points is not None else POINTS), p + gap * n


Q_POLE = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])


@pytest.mark.parametrize("gap", [r * (1 + 1e-9), r, r * (1 - 1e-9), 0.9 * r, 0.5 * r, 0.05 * r])
def test_obstacle_psi_finite_at_and_inside_pole(gap):
    oa, _ = _obstacle_at(Q_POLE, gap)
    f, psi = f_and_psi((oa,), jnp.asarray(Q_POLE))
    assert np.isfinite(float(f)) and float(f) > 0
    assert np.all(np.isfinite(np.asarray(psi))) and np.linalg.norm(np.asarray(psi)) > 0


@pytest.mark.parametrize("gap", [r * (1 + 1e-9), r, 0.9 * r, 0.5 * r])
def test_obstacle_psi_pushes_point_away(gap):
    """At and inside the pole, a small step of q along ψ increases the offending point's distance
    (and so does the directional derivative of d along ψ)."""
    oa, c = _obstacle_at(Q_POLE, gap)
    _, psi = f_and_psi((oa,), jnp.asarray(Q_POLE))
    psi = np.asarray(psi)

    unit = jnp.asarray(psi / np.linalg.norm(psi))
    d0, ddot = _distance_along(jnp.asarray(Q_POLE), jnp.asarray(c), unit)
    np.testing.assert_allclose(float(d0), gap, rtol=1e-9)
    assert float(ddot) > 0
    d1, _ = _distance_along(jnp.asarray(Q_POLE) + 1e-4 * unit, jnp.asarray(c), unit)
    assert float(d1) > float(d0)


@eqx.filter_jit
def _f_psi_vs_centre(oa, centres, q):
    """f and ψ for a batch of obstacle centres (one compile)."""
    return jax.vmap(lambda c: f_and_psi((eqx.tree_at(lambda o: o.centers, oa, c[None]),), q))(centres)


def test_obstacle_potential_grows_monotonically_toward_obstacle():
    """One point, one obstacle: f(d) is 0 beyond R, increases as d decreases, through and below r
    (the softened pole), and stays finite."""
    gaps = np.concatenate([np.linspace(0.9, 0.31, 30), [r * (1 + 1e-6), r, r * (1 - 1e-6)], np.linspace(0.29, 0.02, 20)])
    p = np.asarray(_mid_point(jnp.asarray(Q_POLE)))
    centres = p + gaps[:, None] * np.array([0.6, 0.8])
    oa = ObstacleAvoidance(centres[0], r, R, [(3, 0.5)])
    fs, psis = _f_psi_vs_centre(oa, jnp.asarray(centres), jnp.asarray(Q_POLE))
    fs, psis = np.asarray(fs), np.asarray(psis)
    # the distances really are the gaps
    d = np.linalg.norm(p - centres, axis=1)
    np.testing.assert_allclose(d, gaps, rtol=1e-12)
    assert np.all(np.isfinite(fs)) and np.all(np.isfinite(psis))
    assert np.all(fs[gaps >= R] == 0.0)
    inside_R = gaps < R
    assert np.all(np.diff(fs[inside_R]) > 0)


def test_obstacle_rejects_r_not_below_R():
    with pytest.raises(ValueError, match="need 0 < r < R"):
        ObstacleAvoidance(CENTERS, 0.7, 0.7, POINTS)
    with pytest.raises(ValueError, match="need 0 < r < R"):
        ObstacleAvoidance(CENTERS, 0.8, 0.7, POINTS)


# --- joint limits --------------------------------------------------------------------------------

QMIN = np.array([-1.0, -np.inf, -0.5, -2.0])
QMAX = np.array([1.2, np.inf, 1.5, 0.5])
LIMITS = JointLimits(QMIN, QMAX)
ACTIVE = np.isfinite(QMIN) & np.isfinite(QMAX)


def paper_joint_potential(q):
    """Π_j 1/((q_max,j − q_j)(q_j − q_min,j)) over the limited variables (paper Sec. IV-B)."""
    return np.prod([1.0 / ((QMAX[j] - q[j]) * (q[j] - QMIN[j])) for j in range(4) if ACTIVE[j]])


@pytest.fixture(scope="module")
def inside_states():
    rng = np.random.default_rng(11)
    lo, hi = np.where(ACTIVE, QMIN, -3.0), np.where(ACTIVE, QMAX, 3.0)
    span = hi - lo
    # keep 5 % of the range away from every limit (far from the softened poles)
    return rng.uniform(lo + 0.05 * span, hi - 0.05 * span, (6, 4))


def test_joint_potential_matches_product_formula(inside_states):
    for q in inside_states:
        np.testing.assert_allclose(float(potential((LIMITS,), jnp.asarray(q))), paper_joint_potential(q), rtol=1e-4)


def test_joint_unlimited_variable_takes_no_part(inside_states):
    q = inside_states[0].copy()
    f0 = float(potential((LIMITS,), jnp.asarray(q)))
    q[1] += 2.7  # variable 1 has infinite limits
    assert float(potential((LIMITS,), jnp.asarray(q))) == pytest.approx(f0, rel=1e-14)
    _, psi = f_and_psi((LIMITS,), jnp.asarray(q))
    assert float(psi[1]) == 0.0


def test_joint_psi_is_minus_fd_gradient(inside_states):
    for q in inside_states:
        _, psi = f_and_psi((LIMITS,), jnp.asarray(q))
        g = central_gradient(lambda q_: potential((LIMITS,), q_), q)
        np.testing.assert_allclose(np.asarray(psi), -g, rtol=1e-6, atol=1e-9 * np.linalg.norm(g))


@pytest.mark.parametrize("where", ["at_max", "at_min", "beyond_max", "beyond_min"])
def test_joint_potential_finite_at_and_outside_limits(where, inside_states):
    q = inside_states[0].copy()
    j = 2
    q[j] = {"at_max": QMAX[j], "at_min": QMIN[j], "beyond_max": QMAX[j] + 0.3, "beyond_min": QMIN[j] - 0.3}[where]
    f, psi = f_and_psi((LIMITS,), jnp.asarray(q))
    assert np.isfinite(float(f)) and float(f) > 0
    psi = np.asarray(psi)
    assert np.all(np.isfinite(psi))
    # ψ points back into the admissible interval
    assert psi[j] < 0 if "max" in where else psi[j] > 0


def test_joint_psi_points_inward_near_limits(inside_states):
    q = inside_states[0].copy()
    q[0] = QMAX[0] - 0.01
    assert float(f_and_psi((LIMITS,), jnp.asarray(q))[1][0]) < 0
    q[0] = QMIN[0] + 0.01
    assert float(f_and_psi((LIMITS,), jnp.asarray(q))[1][0]) > 0


def test_joint_limits_reject_inverted_limits():
    with pytest.raises(ValueError, match="need q_min < q_max"):
        JointLimits([0.0, 1.0], [1.0, 0.5])
    with pytest.raises(ValueError, match="equal length"):
        JointLimits([0.0, 1.0], [1.0])


# --- combination -----------------------------------------------------------------------------------


def test_no_subtask_gives_zero_psi():
    q = jnp.asarray(Q_POLE)
    assert float(subtask_potential((), ROBOT, q)) == 0.0
    np.testing.assert_array_equal(np.asarray(null_space_velocity((), ROBOT, q)), np.zeros(4))


def test_psi_of_several_subtasks_is_sum(active_states):
    """Sec. IV: several subtasks → the sum of the negative gradients."""
    lim = LIMITS
    for q in active_states[:3]:
        q = jnp.asarray(q)
        f_o, psi_o = f_and_psi((OBST,), q)
        f_l, psi_l = f_and_psi((lim,), q)
        f_b, psi_b = f_and_psi((OBST, lim), q)
        np.testing.assert_allclose(float(f_b), float(f_o) + float(f_l), rtol=1e-12)
        np.testing.assert_allclose(np.asarray(psi_b), np.asarray(psi_o) + np.asarray(psi_l), rtol=1e-10, atol=1e-14)
