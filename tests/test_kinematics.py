"""Forward kinematics: the tip h(q), its Jacobian, points on links, the chord factor S(θ).

Independent reference: a numpy walk along the chain that places every soft link by integrating
its constant-curvature tangent in closed form, ``∫₀^{σL} [sin(φ + θs/L), cos(φ + θs/L)] ds =
(L/θ)[cos φ − cos(φ + σθ), sin(φ + σθ) − sin φ]`` (no chord factor, no series).
"""

import functools

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from conftest import BUILTINS, random_states

import hyriso_jax as hj


# ---------------------------------------------------------------------------------------------
# independent numpy reference
# ---------------------------------------------------------------------------------------------
def _arc(L, phi, theta, sigma=1.0):
    if theta == 0.0:
        return sigma * L * np.array([np.sin(phi), np.cos(phi)])
    return (L / theta) * np.array([np.cos(phi) - np.cos(phi + sigma * theta), np.sin(phi + sigma * theta) - np.sin(phi)])


def np_chain(robot, q):
    """(tip, bases, base orientations) by walking the chain with the arc integral."""
    s = robot.structure
    lengths = np.asarray(robot.lengths)
    q = np.asarray(q, dtype=float)
    p, phi = np.zeros(2), 0.0
    bases, phis = [], []
    for i in range(s.n_links):
        if s.joint_var[i] >= 0:
            phi += q[s.joint_var[i]]
        bases.append(p.copy())
        phis.append(phi)
        if s.kinds[i] == "rigid":
            p = p + lengths[i] * np.array([np.sin(phi), np.cos(phi)])
        else:
            theta = q[s.bend_var[i]]
            p = p + _arc(lengths[i], phi, theta)
            phi += theta
    return p, np.array(bases), np.array(phis)


def np_jacobian_fd(robot, q, eps=1e-6):
    q = np.asarray(q, dtype=float)
    cols = []
    for j in range(q.size):
        e = np.zeros_like(q)
        e[j] = eps
        cols.append((np_chain(robot, q + e)[0] - np_chain(robot, q - e)[0]) / (2 * eps))
    return np.stack(cols, axis=1)


# ---------------------------------------------------------------------------------------------
# compiled helpers (one compile per robot structure)
# ---------------------------------------------------------------------------------------------
def _tip_derivatives(robot, q):
    """h, J and the Hessian of h (plain autodiff) at a batch of states."""
    f = lambda q_: hj.tip_position(robot, q_)  # noqa: E731
    return jax.vmap(lambda x: (f(x), hj.tip_jacobian(robot, x), jax.hessian(f)(x)))(q)


def _all_link_points(robot, q, sigmas):
    """For a batch of states and every link: the points at arc fractions ``sigmas`` and their
    σ-derivatives (dense, by ``link_points`` and one jvp), the points and orientations at every
    50th σ by ``link_point`` / ``link_orientation``, the tip and the body points."""
    n, k = robot.structure.n_links, sigmas.shape[0]
    links = tuple(i for i in range(n) for _ in range(k))
    sig_flat = jnp.tile(sigmas, n)
    sparse = sigmas[::50]

    def one(q):
        dense = lambda s: hj.link_points(robot, q, links, s).reshape(n, k, 2)  # noqa: E731
        pts, dpts = jax.jvp(dense, (sig_flat,), (jnp.ones_like(sig_flat),))
        single = jnp.stack([jax.vmap(lambda s, i=i: hj.link_point(robot, q, i, s))(sparse) for i in range(n)])
        phis = jnp.stack([jax.vmap(lambda s, i=i: hj.link_orientation(robot, q, i, s))(sparse) for i in range(n)])
        return pts, dpts, single, phis, hj.tip_position(robot, q), hj.body_points(robot, q)

    return jax.vmap(one)(q)


@jax.jit
def _kinematics(robot, q_tip, q_link, sigmas):
    """Everything the kinematics tests need from one design, in one compiled call."""
    return _tip_derivatives(robot, q_tip), _all_link_points(robot, q_link, sigmas)


SIGMAS = jnp.linspace(0.0, 1.0, 2001)
N_RANDOM = 24
PATTERNS = ("all", "first", "last")
DELTAS = (0.0, 1e-6, -1e-6)
FD_EPS = 1e-5


def _tip_states(robot):
    """N_RANDOM random states (3 with θ = 0), the θ ∈ {0, ±1e-6} triples of three zero patterns,
    ±FD_EPS steps around the first (all-zero) triple, then q = 0 and q = 0.1 e₁."""
    q_rand = np.asarray(random_states(robot, N_RANDOM, seed=7, scale=2.5, zero_soft=3)[0])
    soft = list(robot.structure.soft_vars)
    base = np.random.default_rng(11).uniform(-1.5, 1.5, robot.n_vars)
    zero_states = []
    for pattern in PATTERNS:
        idx = soft if pattern == "all" else [soft[0]] if pattern == "first" else [soft[-1]]
        for delta in DELTAS:
            qq = base.copy()
            qq[idx] = delta
            zero_states.append(qq)
    fd_states = []
    for j in range(robot.n_vars):
        e = np.zeros(robot.n_vars)
        e[j] = FD_EPS
        fd_states += [zero_states[0] + e, zero_states[0] - e]
    upright = np.zeros((2, robot.n_vars))
    upright[1, 0] = 0.1
    return q_rand, np.array(zero_states), np.array(fd_states), upright


def _link_states(robot):
    q_bent = np.random.default_rng(21).uniform(-2.0, 2.0, robot.n_vars)
    q_straight = q_bent.copy()
    q_straight[list(robot.structure.soft_vars)] = 0.0
    return q_bent, q_straight


@functools.cache
def _kinematics_results(name):
    robot = BUILTINS[name]()
    parts = _tip_states(robot)
    q_link = np.stack(_link_states(robot))
    tip, link = _kinematics(robot, jnp.asarray(np.concatenate(parts)), jnp.asarray(q_link), SIGMAS)
    return robot, parts, [np.asarray(x) for x in tip], [np.asarray(x) for x in link]


@pytest.fixture(scope="module", params=list(BUILTINS))
def tipdata(request):
    """h, J, ∂²h of one design at the states of _tip_states."""
    robot, parts, (h, J, H), _ = _kinematics_results(request.param)
    n = np.cumsum([0] + [len(x) for x in parts])
    sl = [slice(n[i], n[i + 1]) for i in range(4)]
    return dict(
        robot=robot, q=parts[0], h=h[sl[0]], J=J[sl[0]],
        zero_q=parts[1], zero_h=h[sl[1]], zero_J=J[sl[1]], zero_H=H[sl[1]],
        fd_J=J[sl[2]], upright_h=h[sl[3]],
    )


# ---------------------------------------------------------------------------------------------
# the paper robot at q0
# ---------------------------------------------------------------------------------------------
def test_paper_tip_at_q0(ref, paper_lib):
    h = paper_lib["outputs"]["paper"]["h"][0]
    np.testing.assert_allclose(h, ref["h_paper"], atol=5e-7, rtol=0)  # the published 6 decimals
    np.testing.assert_allclose(h, ref["h"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(h, np_chain(hj.paper_robot(), ref["q"])[0], atol=1e-14, rtol=0)


def test_paper_jacobian_at_q0(ref, paper_lib):
    np.testing.assert_allclose(paper_lib["outputs"]["paper"]["J"][0], ref["J"], atol=1e-9, rtol=0)


def test_zero_configuration_points_straight_up(tipdata):
    """Orientation 0 points along +y; a positive base angle turns the arm toward +x."""
    total = float(np.sum(np.asarray(tipdata["robot"].lengths)))
    np.testing.assert_allclose(tipdata["upright_h"][0], [0.0, total], atol=1e-14)
    assert tipdata["upright_h"][1, 0] > 0


# ---------------------------------------------------------------------------------------------
# all designs at random states
# ---------------------------------------------------------------------------------------------
def test_tip_matches_arc_integration(tipdata):
    robot = tipdata["robot"]
    h_ref = np.stack([np_chain(robot, x)[0] for x in tipdata["q"]])
    np.testing.assert_allclose(tipdata["h"], h_ref, atol=1e-13, rtol=0)


def test_tip_jacobian_matches_finite_differences(tipdata):
    robot = tipdata["robot"]
    # states 0-2 have θ = 0, where the arc formula loses digits to cancellation at θ = ±1e-6
    J_fd = np.stack([np_jacobian_fd(robot, x) for x in tipdata["q"][3:15]])
    np.testing.assert_allclose(tipdata["J"][3:15], J_fd, atol=1e-8, rtol=0)


# ---------------------------------------------------------------------------------------------
# θ = 0 exactly: finite and continuous h, J, ∂²h
# ---------------------------------------------------------------------------------------------
def test_straight_soft_links_finite(tipdata):
    for key in ("h", "J", "zero_h", "zero_J", "zero_H", "fd_J"):
        assert np.all(np.isfinite(tipdata[key])), key
    assert np.count_nonzero(tipdata["zero_q"] == 0.0) >= len(PATTERNS)


def test_straight_soft_links_continuous(tipdata):
    """Values at θ = 0 and at θ = ±1e-6 differ by O(1e-6), for h, J and ∂²h."""
    h, J, H = tipdata["zero_h"], tipdata["zero_J"], tipdata["zero_H"]
    for k in range(0, len(h), len(DELTAS)):  # (θ = 0, +1e-6, −1e-6) triples
        for quantity in (h, J, H):
            for other in (k + 1, k + 2):
                diff = np.max(np.abs(quantity[k] - quantity[other]))
                assert diff < 1e-5, diff
        np.testing.assert_allclose(H[k], np.swapaxes(H[k], -1, -2), atol=1e-14)
        # the one-sided Jacobians average to the value at 0 up to O(δ²)
        np.testing.assert_allclose(0.5 * (J[k + 1] + J[k + 2]), J[k], atol=1e-10)


def test_straight_soft_links_derivatives_are_right(tipdata):
    """J at θ = 0 against central differences of the arc-integral reference (step 1e-4, across
    θ = 0); ∂²h at θ = 0 against central differences of J."""
    robot = tipdata["robot"]
    for k in range(0, len(tipdata["zero_q"]), len(DELTAS)):
        J_fd = np_jacobian_fd(robot, tipdata["zero_q"][k], eps=1e-4)
        np.testing.assert_allclose(tipdata["zero_J"][k], J_fd, atol=1e-7)
    Jp = tipdata["fd_J"]
    H_fd = np.stack([(Jp[2 * j] - Jp[2 * j + 1]) / (2 * FD_EPS) for j in range(robot.n_vars)], axis=-1)
    np.testing.assert_allclose(tipdata["zero_H"][0], H_fd, atol=1e-8)


def test_straight_soft_links_continue_the_chain(tipdata):
    """All θ = 0: every soft link continues its base orientation straight (closed-form tip)."""
    robot = tipdata["robot"]
    s = robot.structure
    q = tipdata["zero_q"][0]
    assert np.all(q[list(s.soft_vars)] == 0.0)
    phi, tip = 0.0, np.zeros(2)
    for i in range(s.n_links):
        if s.joint_var[i] >= 0:
            phi += q[s.joint_var[i]]
        tip += float(robot.lengths[i]) * np.array([np.sin(phi), np.cos(phi)])
    np.testing.assert_allclose(tipdata["zero_h"][0], tip, atol=1e-14)


# ---------------------------------------------------------------------------------------------
# the chord factor S(x) = sin(x/2)/(x/2)
# ---------------------------------------------------------------------------------------------
_S = hj.chord_factor
_dS = jax.grad(_S)
_d2S = jax.grad(_dS)
_d3S = jax.grad(_d2S)
_d4S = jax.grad(_d3S)

DIRECT_POINTS = (0.2, 0.05, -0.05, -0.2, 0.3, 1.0, 2.0, 5.0, 1e-3)
EDGES = (0.1, -0.1)
GRID = np.concatenate([np.linspace(-3.0, -0.01, 30), [0.0], np.linspace(0.01, 3.0, 30)])


@pytest.fixture(scope="module")
def chord():
    """S and its first four derivatives (nested jax.grad) at every point the tests need, in one
    compiled call: point[x] = [S, dS, d2S, d3S, d4S] at x; grid and mirror = the same on GRID, -GRID."""
    pts = [0.0, *DIRECT_POINTS]
    for e in EDGES:
        pts += [e - 1e-12, e, e + 1e-12]
    xs = np.concatenate([pts, GRID, -GRID])
    f = jax.jit(jax.vmap(lambda y: jnp.stack([_S(y), _dS(y), _d2S(y), _d3S(y), _d4S(y)])))
    d = np.asarray(f(jnp.asarray(xs)))
    n = len(pts)
    return dict(point={x: d[k] for k, x in enumerate(pts)}, grid=d[n : n + len(GRID)], mirror=d[n + len(GRID) :])


def _mp_derivatives(x, orders=3):
    mpmath.mp.dps = 40
    f = lambda y: mpmath.sin(y / 2) / (y / 2)  # noqa: E731
    return [float(mpmath.diff(f, mpmath.mpf(x), k)) for k in range(orders)]


def test_chord_factor_at_zero(chord):
    # S = 1 - x^2/24 + x^4/1920 - ...: S(0) = 1, S'(0) = 0, S''(0) = -1/12, S'''(0) = 0, S''''(0) = 1/80
    np.testing.assert_allclose(chord["point"][0.0], [1.0, 0.0, -1.0 / 12, 0.0, 1.0 / 80], atol=1e-15, rtol=0)


@pytest.mark.parametrize("x", DIRECT_POINTS)
def test_chord_factor_matches_direct_formula(chord, x):
    """S, S', S'' against the derivatives of sin(x/2)/(x/2) (mpmath, 40 digits), on both sides of
    the series threshold 0.1."""
    np.testing.assert_allclose(chord["point"][x][:3], _mp_derivatives(x), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("edge", EDGES)
def test_chord_factor_continuous_across_series_threshold(chord, edge):
    below, at, above = (chord["point"][edge + d][:3] for d in (-1e-12, 0.0, 1e-12))
    np.testing.assert_allclose(below, above, atol=1e-12, rtol=0)
    np.testing.assert_allclose(at, below, atol=1e-12, rtol=0)
    for row in (below, at, above):  # both sides equal the exact values at the threshold
        np.testing.assert_allclose(row, _mp_derivatives(edge), rtol=1e-12, atol=1e-12)


def test_chord_factor_is_even_and_smooth(chord):
    g, m = chord["grid"], chord["mirror"]
    assert np.all(np.isfinite(g)) and np.all(np.isfinite(m))
    # S is even: S^(k)(-x) = (-1)^k S^(k)(x)
    signs = np.array([1.0, -1.0, 1.0, -1.0, 1.0])
    np.testing.assert_allclose(m, g * signs, atol=1e-12)
    # S' and S'' agree with central differences of S and S' on the grid (no jump anywhere)
    for k in (0, 1):
        fd = (g[2:30, k] - g[0:28, k]) / (GRID[2:30] - GRID[0:28])
        np.testing.assert_allclose(fd, g[1:29, k + 1], atol=2e-3)


# ---------------------------------------------------------------------------------------------
# points on links
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=list(BUILTINS))
def link_geometry(request):
    robot, _, _, res = _kinematics_results(request.param)
    out = {}
    for k, (label, q) in enumerate(zip(("bent", "straight"), _link_states(robot))):
        dense, dpts, pts, phis, tip, body = (x[k] for x in res)
        out[label] = dict(q=q, dense=dense, dpts=dpts, pts=pts, phis=phis, tip=tip, body=body)
    return robot, out


SPARSE = np.asarray(SIGMAS)[::50]  # the σ values of g["pts"] / g["phis"] (link_point, link_orientation)


@pytest.mark.parametrize("label", ["bent", "straight"])
def test_link_point_ends(link_geometry, label):
    """σ = 0 is the link's base, σ = 1 its tip = the next link's base; the last tip is h(q)."""
    robot, geo = link_geometry
    g = geo[label]
    assert SPARSE[0] == 0.0 and SPARSE[-1] == 1.0
    np.testing.assert_allclose(g["pts"][0, 0], [0.0, 0.0], atol=1e-15)  # base at the origin
    for i in range(robot.structure.n_links - 1):
        np.testing.assert_allclose(g["pts"][i, -1], g["pts"][i + 1, 0], atol=1e-14)  # tip = next base
    np.testing.assert_allclose(g["pts"][-1, -1], g["tip"], atol=1e-14)
    # and against the arc-integral walk
    _, bases, phis = np_chain(robot, g["q"])
    np.testing.assert_allclose(g["pts"][:, 0], bases, atol=1e-13)
    np.testing.assert_allclose(g["phis"][:, 0], phis, atol=1e-14)


def test_link_points_follow_the_arc(link_geometry):
    """Every point of a soft link equals the arc-integral formula, of a rigid link the segment;
    the orientation along a soft link is φ + σθ."""
    robot, geo = link_geometry
    s = robot.structure
    g = geo["bent"]
    for i in range(s.n_links):
        base, phi = g["pts"][i, 0], g["phis"][i, 0]
        L = float(robot.lengths[i])
        if s.kinds[i] == "rigid":
            expected = base + np.outer(SPARSE, L * np.array([np.sin(phi), np.cos(phi)]))
            np.testing.assert_allclose(g["phis"][i], phi, atol=1e-15)
        else:
            theta = g["q"][s.bend_var[i]]
            expected = np.stack([base + _arc(L, phi, theta, sgm) for sgm in SPARSE])
            np.testing.assert_allclose(g["phis"][i], phi + SPARSE * theta, atol=1e-14)
        np.testing.assert_allclose(g["pts"][i], expected, atol=1e-13)


def test_straight_soft_link_is_a_straight_line(link_geometry):
    robot, geo = link_geometry
    g = geo["straight"]
    for i in np.flatnonzero(np.array(robot.structure.kinds) == "soft"):
        for pts, sig in ((g["pts"][i], SPARSE), (g["dense"][i], np.asarray(SIGMAS))):
            p0, p1 = pts[0], pts[-1]
            rel = pts - p0
            chord = p1 - p0
            cross = rel[:, 0] * chord[1] - rel[:, 1] * chord[0]
            np.testing.assert_allclose(cross, 0.0, atol=1e-14)
            np.testing.assert_allclose(np.linalg.norm(rel, axis=1), sig * float(robot.lengths[i]), atol=1e-14)


@pytest.mark.parametrize("label", ["bent", "straight"])
def test_soft_link_is_inextensible(link_geometry, label):
    """Arc length ∫₀¹ ‖∂p/∂σ‖ dσ = L (trapezoid over 2001 σ; the speed is L everywhere); the
    polyline through the points agrees to O(1/N²)."""
    robot, geo = link_geometry
    g = geo[label]
    sig = np.asarray(SIGMAS)
    for i in np.flatnonzero(np.array(robot.structure.kinds) == "soft"):
        L = float(robot.lengths[i])
        if label == "bent":
            assert abs(g["q"][robot.structure.bend_var[i]]) > 0.05  # genuinely bent
        speed = np.linalg.norm(g["dpts"][i], axis=1)
        np.testing.assert_allclose(speed, L, rtol=1e-13)
        arc = np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(sig))
        np.testing.assert_allclose(arc, L, rtol=1e-13)
        polyline = np.sum(np.linalg.norm(np.diff(g["dense"][i], axis=0), axis=1))
        np.testing.assert_allclose(polyline, L, rtol=1e-6)
        assert polyline <= L * (1 + 1e-14)  # a chord is never longer than the arc


@pytest.mark.parametrize("label", ["bent", "straight"])
def test_body_points(link_geometry, label):
    """Soft mass at the chord centre = midpoint of base and tip; rigid at σ = ½; motor at the base;
    end effector at the tip."""
    robot, geo = link_geometry
    g = geo[label]
    s = robot.structure
    assert g["body"].shape == (len(s.point_bodies), 2)
    mid = 20
    assert SPARSE[mid] == 0.5
    for b, (kind, i, _) in enumerate(s.point_bodies):
        if kind == "motor":
            expected = g["pts"][i, 0]
        elif kind == "ee":
            expected = g["tip"]
        elif s.kinds[i] == "rigid":
            expected = g["pts"][i, mid]
        else:
            expected = 0.5 * (g["pts"][i, 0] + g["pts"][i, -1])
        np.testing.assert_allclose(g["body"][b], expected, atol=1e-14, err_msg=f"{kind} {i}")


@pytest.mark.parametrize("label", ["bent", "straight"])
def test_link_points_matches_link_point(link_geometry, label):
    robot, geo = link_geometry
    g = geo[label]
    np.testing.assert_allclose(g["dense"][:, ::50], g["pts"], atol=1e-15)
