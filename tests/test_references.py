"""Task-space references (hyriso_jax.references) against the paper's formulas (Sec. V-B)."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax.references import Circle, SetPoint, Waypoints, paper_circle, paper_lines, reference_velocity  # noqa: E402

W = 0.25 * np.pi
TIMES = [0.0, 0.37, 1.0, 2.9, 7.25, 13.1, 24.0]


def paper_circle_formula(t):
    """Sec. V-B-1: x = −0.75 + 1.75 sin(0.25πt), y = 2.5 + cos(0.25πt)."""
    return np.array([-0.75 + 1.75 * np.sin(W * t), 2.5 + np.cos(W * t)])


def paper_circle_velocity(t):
    return np.array([1.75 * W * np.cos(W * t), -W * np.sin(W * t)])


# Table I, row by row: (t_start, t_end, X_d(t), Ẋ_d(t))
TABLE_I = [
    (0.0, 2.0, lambda t: [-0.75, 3.25], [0.0, 0.0]),
    (2.0, 5.75, lambda t: [-0.75 + 0.2 * (t - 2), 3.25], [0.2, 0.0]),
    (5.75, 17.0, lambda t: [0.0, 3.25 - 0.2 * (t - 5.75)], [0.0, -0.2]),
    (17.0, 27.0, lambda t: [0.2 * (t - 17), 1.0], [0.2, 0.0]),
    (27.0, 32.0, lambda t: [2.0, 1 + 0.2 * (t - 27)], [0.0, 0.2]),
    (32.0, 37.0, lambda t: [2 - 0.2 * (t - 32), 2.0], [-0.2, 0.0]),
    (37.0, 39.5, lambda t: [1.0, 2 - 0.2 * (t - 37)], [0.0, -0.2]),
]
TABLE_I_TIMES = [0.0, 2.0, 5.75, 17.0, 27.0, 32.0, 37.0, 39.5]


@pytest.mark.parametrize("t", TIMES)
def test_paper_circle_matches_formula(t):
    ref = paper_circle()
    np.testing.assert_allclose(np.asarray(ref(jnp.asarray(t))), paper_circle_formula(t), rtol=0, atol=1e-14)


@pytest.mark.parametrize("t", TIMES)
def test_reference_velocity_is_analytic_derivative(t):
    xd, xd_dot = reference_velocity(paper_circle(), jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(xd), paper_circle_formula(t), atol=1e-14)
    np.testing.assert_allclose(np.asarray(xd_dot), paper_circle_velocity(t), atol=1e-14)


def test_general_circle_with_phase():
    c, rad, om, ph = np.array([0.3, -1.2]), np.array([0.4, 2.0]), 1.3, 0.7
    ref = Circle(center=c, radii=rad, omega=om, phase=ph)
    for t in (0.0, 0.5, 3.3):
        w = om * t + ph
        xd, xd_dot = reference_velocity(ref, jnp.asarray(t))
        np.testing.assert_allclose(np.asarray(xd), c + rad * np.array([np.sin(w), np.cos(w)]), atol=1e-14)
        np.testing.assert_allclose(np.asarray(xd_dot), om * rad * np.array([np.cos(w), -np.sin(w)]), atol=1e-14)
    assert ref.breakpoints().shape == (0,)  # smooth: no kinks


@pytest.mark.parametrize("row", range(len(TABLE_I)))
def test_paper_lines_inside_each_segment(row):
    t0, t1, formula, slope = TABLE_I[row]
    ref = paper_lines()
    for frac in (0.1, 0.5, 0.9):
        t = t0 + frac * (t1 - t0)
        xd, xd_dot = reference_velocity(ref, jnp.asarray(t))
        np.testing.assert_allclose(np.asarray(xd), formula(t), atol=1e-12)
        np.testing.assert_allclose(np.asarray(xd_dot), slope, atol=1e-12)


def test_paper_lines_continuous_at_table_times():
    """Consecutive rows of Table I meet at their common time."""
    ref = paper_lines()
    for (_, t1, f_prev, _), (t0, _, f_next, _) in zip(TABLE_I[:-1], TABLE_I[1:]):
        assert t1 == t0
        np.testing.assert_allclose(f_prev(t1), f_next(t0), atol=1e-12)
        np.testing.assert_allclose(np.asarray(ref(jnp.asarray(t0))), f_next(t0), atol=1e-12)


@pytest.mark.parametrize("t", [39.5, 39.6, 41.0, 45.0, 100.0])
def test_paper_lines_constant_after_last_time(t):
    xd, xd_dot = reference_velocity(paper_lines(), jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(xd), [1.0, 1.5], atol=1e-12)
    if t > 39.5:
        np.testing.assert_array_equal(np.asarray(xd_dot), [0.0, 0.0])


def test_paper_lines_breakpoints_are_table_times():
    np.testing.assert_array_equal(np.asarray(paper_lines().breakpoints()), TABLE_I_TIMES)


def test_waypoints_hold_before_first_time():
    ref = Waypoints([1.0, 2.0], [[0.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(np.asarray(ref(jnp.asarray(0.0))), [0.0, 0.0])
    np.testing.assert_allclose(np.asarray(ref(jnp.asarray(1.25))), [0.25, 0.5])


@pytest.mark.parametrize("times", [[0.0, 2.0, 2.0], [0.0, 3.0, 1.0], [5.0, 4.0, 6.0]])
def test_waypoints_reject_non_increasing_times(times):
    with pytest.raises(ValueError, match="waypoints.times: must be strictly increasing"):
        Waypoints(times, np.zeros((3, 2)))


def test_waypoints_reject_shape_mismatch():
    with pytest.raises(ValueError, match="waypoints: times must be"):
        Waypoints([0.0, 1.0, 2.0], np.zeros((2, 2)))


def test_setpoint_constant_with_zero_velocity():
    ref = SetPoint([0.4, -2.0])
    for t in (0.0, 3.0, 17.5):
        xd, xd_dot = reference_velocity(ref, jnp.asarray(t))
        np.testing.assert_array_equal(np.asarray(xd), [0.4, -2.0])
        np.testing.assert_array_equal(np.asarray(xd_dot), [0.0, 0.0])
