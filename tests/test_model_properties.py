"""Property-based tests (hypothesis) of the model on randomly generated robots.

Random serial chains of 1-4 rigid / soft links (first joint revolute, the others revolute or
fixed; optional motor masses, end-effector mass, shared soft parameters, one to three actuator
groups; soft links with chord-point or arc mass) with random lengths, masses, inertias,
stiffness, damping, gains and gravity, at random states.  Checked properties:

1. M(q) is symmetric positive definite (Cholesky succeeds, λ_min > 0);
2. Ṁ − 2C is skew-symmetric, with Ṁ = jax.jvp of ``mass_matrix`` along q̇ (independent of C);
3. Y₂(q, q̇, v, a) Θ₂ = A⁻¹(M a + C v + D v + K q + G) from the library's separate matrices;
4. energy: dE/dt = −q̇ᵀ D q̇ + q̇ᵀ(A p + Jᵀ F) at states (E = T + U, d/dt by jax.jvp along
   (q̇, q̈ = forward_dynamics)), and E is conserved along a 0.2 s RK4 integration with p = 0,
   F = 0 and D = 0 (drift at roundoff level, or vanishing with the step as RK4's error does).

Exclusion (property 1, and wherever M is inverted): the augmented model has a *known* null
motion when a run of straight soft links starts at a revolute joint and ends at the tip or at the
next revolute joint (soft link with revolute base joint: joint rate a, bending rate −2a, then
alternately +2a / −2a on following fixed soft links, and −(±a) on the closing revolute joint
keeps every chord centre and everything beyond still; a soft link has no rotational inertia), so
M is singular when every θ of such a run is 0 (see test_dynamics.py, RSRRSS).  A run with an
arc-mass link is no such run: an arc moves mass under every motion of its (φ, θ), and the
arc-mass designs (``ARC_POOL``) are checked with every θ = 0.  For those runs
("singular runs", :func:`singular_runs`) the bending angles are drawn with |θ| ≥ 0.3, and
:func:`test_known_null_motion_of_straight_singular_runs` asserts the null motion itself so that a
model change is noticed.  Every other soft θ may be exactly 0.  The RK4 integration runs only on
designs without singular runs (``RK4_POOL``): on the others the motion is drawn towards θ = 0, where
M⁻¹ blows up and a fixed-step integration meets the singularity; the pointwise energy-rate check
covers them.

Compiling is the expensive part: the structure is drawn from a fixed pool (``POOL``, generated once
by a seeded generator plus hand-picked designs) and every number freely, and one jitted function per
check takes the robot as an argument, so it compiles once per structure.
"""

from __future__ import annotations

import dataclasses
import functools

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.xla_flags import compiler_options  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Structures
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Shape:
    """The structural (compile-relevant) part of a random robot."""

    kinds: tuple[str, ...]
    joints: tuple[str, ...]
    motors: tuple[bool, ...]  # a motor mass at the base joint (revolute joints of links 2..)
    ee: bool  # an end-effector mass
    var_groups: tuple[int, ...]  # per configuration variable, its actuator group
    shared_soft: bool  # every soft link uses the shared "k" and "d"
    arc: tuple[bool, ...] = ()  # per link: a soft link with mass_model = "arc" (empty: none)

    @property
    def n_groups(self) -> int:
        return max(self.var_groups) + 1

    @property
    def n_links(self) -> int:
        return len(self.kinds)


def n_vars(kinds, joints) -> int:
    return sum(j == "revolute" for j in joints) + sum(k == "soft" for k in kinds)


def singular_runs(kinds, joints, arc=()) -> tuple[tuple[int, ...], ...]:
    """Runs of links (indices) on which M has a null motion when all their θ are 0: a soft link
    with a revolute joint followed by fixed-joint soft links, up to the tip or to the next
    revolute joint, all with chord-point mass (see the module docstring)."""
    runs = []
    n = len(kinds)
    arc = tuple(arc) or (False,) * n
    for i in range(n):
        if kinds[i] == "soft" and joints[i] == "revolute":
            run = [i]
            j = i + 1
            while j < n and kinds[j] == "soft" and joints[j] == "fixed":
                run.append(j)
                j += 1
            if (j == n or joints[j] == "revolute") and not any(arc[k] for k in run):
                runs.append(tuple(run))
    return tuple(runs)


def _random_shape(rng: np.random.Generator, n_links: int) -> Shape:
    kinds = tuple(rng.choice(["rigid", "soft"]) for _ in range(n_links))
    joints = ("revolute",) + tuple(rng.choice(["revolute", "fixed"]) for _ in range(n_links - 1))
    motors = tuple(bool(i > 0 and joints[i] == "revolute" and rng.random() < 0.6) for i in range(n_links))
    alpha = n_vars(kinds, joints)
    n_groups = int(rng.integers(1, min(3, alpha) + 1))
    groups = list(rng.integers(0, n_groups, alpha))
    groups[:n_groups] = rng.permutation(n_groups)  # every group used
    return Shape(tuple(str(k) for k in kinds), tuple(str(j) for j in joints), motors, bool(rng.random() < 0.7),
                 tuple(int(g) for g in groups), bool(rng.random() < 0.3 and "soft" in kinds))


def _pool() -> tuple[Shape, ...]:
    hand = (
        # a single soft link with a revolute joint (a singular run), end-effector mass, 2 groups
        Shape(("soft",), ("revolute",), (False,), True, (0, 1), False),
        # the paper's RRSS layout (motor, m*, shared k and d)
        Shape(("rigid", "rigid", "soft", "soft"), ("revolute", "revolute", "fixed", "fixed"),
              (False, True, False, False), True, (0, 0, 1, 1), True),
        # a soft-revolute link closed by a revolute joint (RSR, a singular run), motors
        Shape(("rigid", "soft", "rigid"), ("revolute", "revolute", "revolute"), (False, True, True), True,
              (0, 0, 1, 0), False),
        # S(rev) S(fixed) at the tip: a two-link singular run; three groups, no m*
        Shape(("rigid", "soft", "soft"), ("revolute", "revolute", "fixed"), (False, False, False), False,
              (0, 1, 2, 2), False),
    )
    # and three seeded random ones (2, 3, 4 links) with layouts (kinds, joints) not above
    rng = np.random.default_rng(20240607)
    shapes = list(hand)
    for n in (2, 3, 4):
        while True:
            shape = _random_shape(rng, n)
            if all((shape.kinds, shape.joints) != (s.kinds, s.joints) for s in shapes):
                break
        shapes.append(shape)
    return tuple(shapes)


# soft links with arc mass, on the layouts that are singular runs with chord points (and a mixed
# run: chord point, then arc)
ARC_POOL = (
    Shape(("soft",), ("revolute",), (False,), True, (0, 1), False, (True,)),
    Shape(("rigid", "soft", "rigid"), ("revolute", "revolute", "revolute"), (False, True, True), True,
          (0, 0, 1, 0), False, (False, True, False)),
    Shape(("rigid", "soft", "soft"), ("revolute", "revolute", "fixed"), (False, False, False), True,
          (0, 1, 2, 2), True, (False, False, True)),
)
POOL = _pool() + ARC_POOL


# ---------------------------------------------------------------------------------------------
# Strategies
# ---------------------------------------------------------------------------------------------


def _f(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def robots(draw, pool=POOL, shapes=None, gravity_on=False):
    shape = draw(st.sampled_from(pool)) if shapes is None else draw(shapes)
    names = [f"g{k}" for k in range(shape.n_groups)]
    groups = {g: draw(_f(0.05, 5.0)) for g in names}
    shared = {}
    if shape.shared_soft:
        shared = {"k": draw(_f(0.0, 2.0)), "d": draw(_f(0.0, 1.0))}
    links, var = [], 0
    for i, (kind, joint) in enumerate(zip(shape.kinds, shape.joints)):
        kw = dict(kind=kind, joint=joint, length=draw(_f(0.2, 2.0)), mass=draw(_f(0.1, 3.0)))
        if joint == "revolute":
            kw["joint_group"] = names[shape.var_groups[var]]
            var += 1
            if shape.motors[i]:
                kw["motor_mass"] = draw(_f(0.0, 1.0))
        if kind == "rigid":
            # about the centroid: from 0 up to twice a uniform rod's m L²/12
            kw["inertia"] = draw(_f(0.0, 2.0)) * kw["mass"] * kw["length"] ** 2 / 12
        else:
            kw["bending_group"] = names[shape.var_groups[var]]
            var += 1
            kw["stiffness"] = "k" if shape.shared_soft else draw(_f(0.0, 2.0))
            kw["damping"] = "d" if shape.shared_soft else draw(_f(0.0, 1.0))
            if shape.arc and shape.arc[i]:
                kw["mass_model"] = "arc"
        links.append(hj.LinkSpec(**kw))
    some = st.tuples(_f(-10.0, 10.0), _f(-10.0, 10.0)).filter(lambda g: abs(g[0]) + abs(g[1]) > 1.0)
    gravity = draw(some if gravity_on else st.one_of(st.just((0.0, 0.0)), some))
    ee = draw(_f(0.0, 1.0)) if shape.ee else None
    robot = hj.make_robot(links, groups, end_effector_mass=ee, shared=shared, gravity=gravity, name="random")
    assert robot.n_vars == len(shape.var_groups)
    return robot


def _bend_strategy(away_from_zero: bool):
    if away_from_zero:
        mag = _f(0.3, 2.0)
        return st.tuples(mag, st.sampled_from([-1.0, 1.0])).map(lambda t: t[0] * t[1])
    return st.one_of(st.just(0.0), _f(-2.0, 2.0))


def configurations(robot: hj.Robot):
    """q: joint angles in [-π, π]; bending angles in [-2, 2] (exactly 0 sometimes), |θ| ≥ 0.3 on
    singular runs."""
    s = robot.structure
    runs = {i for run in singular_runs(s.kinds, s.joints, s.arc_mass) for i in run}
    parts = [None] * s.n_vars
    for i in range(s.n_links):
        if s.joint_var[i] >= 0:
            parts[s.joint_var[i]] = _f(-np.pi, np.pi)
        if s.bend_var[i] >= 0:
            parts[s.bend_var[i]] = _bend_strategy(i in runs)
    return st.tuples(*parts).map(lambda t: np.array(t, dtype=float))


def vectors(n, lo=-2.0, hi=2.0):
    return st.lists(_f(lo, hi), min_size=n, max_size=n).map(lambda x: np.array(x, dtype=float))


@st.composite
def cases(draw, shapes=None, gravity_on=False):
    """(robot, q, q̇, v, a, p, F)."""
    robot = draw(robots(shapes=shapes, gravity_on=gravity_on))
    n = robot.n_vars
    q = draw(configurations(robot))
    qd, v, a = (draw(vectors(n)) for _ in range(3))
    p = draw(vectors(n, -1.0, 1.0))
    force = draw(vectors(2))
    return robot, q, qd, v, a, p, force


SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ---------------------------------------------------------------------------------------------
# Compiled evaluations (one compile per structure)
# ---------------------------------------------------------------------------------------------


def _energy(robot, q, qd):
    return hj.kinetic_energy(robot, q, qd) + hj.potential_energy(robot, q)


# the library's compile options (XLA's older CPU emitters: a markedly faster compile, same results)
_jit = functools.partial(jax.jit, compiler_options=compiler_options() or None)


@_jit
def _evaluate(robot, q, qd, v, a, p, force):
    M = hj.mass_matrix(robot, q)
    _, Mdot = jax.jvp(lambda q_: hj.mass_matrix(robot, q_), (q,), (qd,))  # independent of C
    C = hj.coriolis_matrix(robot, q, qd)
    D = hj.damping_matrix(robot)
    K = hj.stiffness_matrix(robot)
    G = hj.gravity_vector(robot, q)
    gains = hj.actuator_gains(robot)
    Y2 = hj.regressor(robot, q, qd, v, a)
    th = hj.theta(robot)
    qdd = hj.forward_dynamics(robot, q, qd, p, force)
    _, dE = jax.jvp(lambda q_, qd_: _energy(robot, q_, qd_), (q, qd), (qd, qdd))
    J = hj.tip_jacobian(robot, q)
    return dict(M=M, Mdot=Mdot, C=C, D=D, K=K, G=G, gains=gains, Y2=Y2, theta=th, qdd=qdd, dE=dE, J=J)


def evaluate(robot, q, qd, v, a, p, force):
    out = _evaluate(robot, *(jnp.asarray(x) for x in (q, qd, v, a, p, force)))
    return {k: np.asarray(x) for k, x in out.items()}


RK4_T = 0.2
RK4_STEPS = 800  # h = 0.25 ms over RK4_T; the comparison run has h = 0.5 ms (the same program)
_RK4_C = np.array([0.0, 0.5, 0.5, 1.0])
_RK4_W = np.array([1.0, 2.0, 2.0, 1.0]) / 6


@_jit
def _rk4_energy(robot, q0, qd0, h):
    """(E, T, q) at the RK4_STEPS + 1 times of a fixed-step (``h``, traced) classical RK4
    integration of q̈ = forward_dynamics(q, q̇, p = 0).  The four stages are a loop over their
    coefficients, so forward_dynamics is traced (compiled) once."""
    zero = jnp.zeros_like(q0)

    def stage(carry, cw):
        y, k, acc = carry
        c, w = cw
        ys = (y[0] + c * h * k[0], y[1] + c * h * k[1])
        k = (ys[1], hj.forward_dynamics(robot, ys[0], ys[1], zero))
        return (y, k, (acc[0] + w * k[0], acc[1] + w * k[1])), None

    def step(y, _):
        zeros = (zero, zero)
        (_, _, acc), _ = jax.lax.scan(stage, (y, zeros, zeros), (jnp.asarray(_RK4_C), jnp.asarray(_RK4_W)))
        y = (y[0] + h * acc[0], y[1] + h * acc[1])
        return y, (_energy(robot, *y), hj.kinetic_energy(robot, *y), y[0])

    _, (E, T, qs) = jax.lax.scan(step, (q0, qd0), None, length=RK4_STEPS)
    E = jnp.concatenate([_energy(robot, q0, qd0)[None], E])
    T = jnp.concatenate([hj.kinetic_energy(robot, q0, qd0)[None], T])
    return E, T, jnp.concatenate([q0[None], qs])


def rk4_energy(robot, q0, qd0, h):
    return tuple(np.asarray(x) for x in _rk4_energy(robot, jnp.asarray(q0), jnp.asarray(qd0), h))


def undamped(robot: hj.Robot) -> hj.Robot:
    """The robot with every soft damping set to 0 (values are leaves: no recompilation)."""
    s = robot.structure
    idx = sorted({k for k in s.damping_idx if k >= 0})
    if not idx:
        return robot
    return eqx.tree_at(lambda r: r.values, robot, robot.values.at[np.array(idx)].set(0.0))


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------


def _scale(*xs):
    return max(float(np.max(np.abs(x))) for x in xs)


@SETTINGS
@given(cases())
def test_mass_matrix_symmetric_positive_definite(case):
    check_mass_matrix(case)


def check_mass_matrix(case):
    robot, q = case[0], case[1]
    M = evaluate(*case)["M"]
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * _scale(M))
    np.linalg.cholesky(M)  # raises LinAlgError unless positive definite
    eig = np.linalg.eigvalsh(M)
    assert eig[0] > 1e-12 * eig[-1], (eig, hj.describe(robot), q)


@SETTINGS
@given(cases())
def test_mdot_minus_2c_skew_symmetric(case):
    check_skew(case)


def check_skew(case):
    out = evaluate(*case)
    N = out["Mdot"] - 2 * out["C"]
    qd = case[2]
    # Ṁ and C are linear in q̇ with coefficients ∂M/∂q of the size of M (angles are O(1)), so
    # |M|·|q̇| is the scale of their roundoff, also when Ṁ and C themselves vanish.
    scale = _scale(out["Mdot"], out["C"]) + _scale(out["M"]) * float(np.max(np.abs(qd)))
    tol = 1e-12 * (scale + 1e-300)
    np.testing.assert_allclose(N, -N.T, rtol=0, atol=tol)
    assert abs(qd @ N @ qd) <= tol * np.sum(qd**2) * len(qd)


@SETTINGS
@given(cases())
def test_regressor_times_theta_is_scaled_dynamics(case):
    check_regressor(case)


def check_regressor(case):
    _, q, qd, v, a, _, _ = case
    out = evaluate(*case)
    M, C, D, K, G = (out[k] for k in "MCDKG")
    terms = (M @ a, C @ v, D @ v, K @ q, G)
    scaled = sum(terms) / out["gains"]
    # the roundoff scale: |M||a| + |C||v| + ... (not |M a + ...|, which may cancel to 0)
    bound = np.abs(M) @ np.abs(a) + np.abs(C) @ np.abs(v) + np.abs(D) @ np.abs(v) \
        + np.abs(K) @ np.abs(q) + np.abs(G)
    tol = 1e-12 * (float(np.max(bound)) / float(np.min(out["gains"])) + 1e-300)
    np.testing.assert_allclose(out["Y2"] @ out["theta"], scaled, rtol=0, atol=tol)


@SETTINGS
@given(cases())
def test_energy_rate_is_power_of_inputs_minus_dissipation(case):
    """d/dt (T + U) along (q̇, q̈ = forward_dynamics(q, q̇, p, F)) = −q̇ᵀ D q̇ + q̇ᵀ (A p + Jᵀ F)."""
    check_energy_rate(case)


def check_energy_rate(case):
    _, q, qd, v, a, p, force = case
    out = evaluate(*case)
    dissipation = qd @ out["D"] @ qd
    supplied = qd @ (out["gains"] * p) + qd @ (out["J"].T @ force)
    # scale: the power of each generalized force on q̇ (M q̈, C q̇, K q, G, A p, Jᵀ F), and the
    # rate of change of T along q (|q̇|ᵀ|M||q̇| |q̇|), the size of dE's roundoff also when every
    # force happens to be orthogonal to q̇ (e.g. a soft link spinning at constant rate)
    M, C, K, G = (out[k] for k in "MCKG")
    forces = (M @ out["qdd"], C @ qd, K @ q, G, out["gains"] * p, out["J"].T @ force)
    scale = sum(float(np.abs(qd) @ np.abs(f)) for f in forces) + dissipation
    scale += float(np.abs(qd) @ np.abs(M) @ np.abs(qd)) * float(np.max(np.abs(qd)))
    assert np.isfinite(out["dE"])
    np.testing.assert_allclose(out["dE"], supplied - dissipation, rtol=0, atol=1e-10 * scale + 1e-300)


# Designs without singular runs for the integration: on a singular-run design the motion is
# drawn towards θ = 0 (stiffness, gravity) where M⁻¹ blows up, so a fixed-step RK4 integration
# mostly meets the singularity (the pointwise energy-rate test above covers those designs).
RK4_POOL = tuple(shape for shape in POOL if not singular_runs(shape.kinds, shape.joints, shape.arc)) + (
    # a soft link behind a rigid one on a fixed joint, closed by a revolute joint with a motor
    Shape(("rigid", "soft", "rigid"), ("revolute", "fixed", "revolute"), (False, False, True), True,
          (0, 1, 0), False),
    # two rigid links, a rigid extension on a fixed joint, a soft tip link; shared k, d
    Shape(("rigid", "rigid", "rigid", "soft"), ("revolute", "revolute", "fixed", "fixed"),
          (False, True, False, False), False, (0, 0, 1), True),
)


@settings(SETTINGS, max_examples=10)
@given(cases(shapes=st.sampled_from(RK4_POOL)))
def test_energy_conserved_without_damping_and_inputs(case):
    """p = 0, F = 0, D = 0: T + U is constant along a 0.2 s RK4 integration of forward_dynamics.

    The drift (max |E(t) − E(0)|, measured against max T, since E trades between T and U) is
    RK4's truncation error: below 1e-10 max T, or falling at least 6× (4th order: 16×) from
    h = 0.5 ms to h = 0.25 ms and then below 1e-4 max T.  A model error (e.g. a wrong C or G)
    would leave a drift that does not vanish with h."""
    check_rk4_energy(case)


def check_rk4_energy(case):
    robot, q0, qd0 = undamped(case[0]), case[1], case[2]
    h = RK4_T / RK4_STEPS
    E, T, qs = rk4_energy(robot, q0, qd0, h)
    E2, _, _ = rk4_energy(robot, q0, qd0, 2 * h)
    half = RK4_STEPS // 2 + 1  # E2[:half] spans [0, RK4_T]
    assert not singular_runs(robot.structure.kinds, robot.structure.joints, robot.structure.arc_mass)
    assert np.all(np.isfinite(E)) and np.all(np.isfinite(E2[:half])), (E, E2)
    scale = np.max(T) + 1e-300
    drift, drift2 = np.max(np.abs(E - E[0])), np.max(np.abs(E2[:half] - E2[0]))
    info = (drift / scale, drift2 / scale, hj.describe(robot))
    assert drift <= 1e-10 * scale or (drift <= drift2 / 6 and drift <= 1e-4 * scale), info


SINGULAR_POOL = tuple(shape for shape in POOL if singular_runs(shape.kinds, shape.joints, shape.arc))


def null_motion(structure) -> np.ndarray:
    """The predicted null motion of M when every θ on the singular runs is 0: per run, joint rate
    1 and bending −2 on its first link, bending ±2 (alternating) on the following fixed soft links,
    and the closing revolute joint cancels the run's net rotation (sums over runs)."""
    s = structure
    out = np.zeros(s.n_vars)
    for run in singular_runs(s.kinds, s.joints, s.arc_mass):
        out[s.joint_var[run[0]]] += 1.0
        rate = 1.0  # the absolute orientation rate at the current point of the run
        for i in run:
            out[s.bend_var[i]] += -2.0 * rate
            rate = -rate
        after = run[-1] + 1
        if after < s.n_links:
            out[s.joint_var[after]] += -rate
    return out


@settings(SETTINGS, max_examples=12)
@given(cases(shapes=st.sampled_from(SINGULAR_POOL)))
def test_known_null_motion_of_straight_singular_runs(case):
    """Documents the excluded designs (module docstring): with θ = 0 on every singular run, M has
    the predicted null motion (if the model changes so that it does not, revise the exclusion)."""
    robot, q = case[0], case[1].copy()
    s = robot.structure
    runs = singular_runs(s.kinds, s.joints, s.arc_mass)
    q[[s.bend_var[i] for run in runs for i in run]] = 0.0
    out = evaluate(robot, q, *case[2:])
    M, n = out["M"], null_motion(s)
    assert np.max(np.abs(M @ n)) <= 1e-12 * _scale(M) * np.max(np.abs(n))
    # one null direction per run (the runs' motions are independent)
    eig = np.linalg.eigvalsh(M)
    assert np.sum(eig <= 1e-12 * eig[-1]) == len(runs), eig


# ---------------------------------------------------------------------------------------------
# Arc mass: regular with straight soft links, energy balance with gravity
# ---------------------------------------------------------------------------------------------


@settings(SETTINGS, max_examples=15)
@given(cases(shapes=st.sampled_from(ARC_POOL)))
def test_arc_mass_properties(case):
    """Properties 1-4 (pointwise) on the arc-mass designs alone (the pool-wide tests draw them
    rarely): M SPD, Ṁ − 2C skew-symmetric, Y₂Θ₂ = scaled dynamics, the energy rate."""
    assert case[0].structure.arc_links
    check_mass_matrix(case)
    check_skew(case)
    check_regressor(case)
    check_energy_rate(case)


@settings(SETTINGS, max_examples=9)
@given(cases(shapes=st.sampled_from(ARC_POOL)))
def test_arc_mass_matrix_positive_definite_with_straight_soft_links(case):
    """Every θ = 0 on the arc-mass designs (whose chord-point versions have singular runs there):
    M is positive definite."""
    robot, q = case[0], case[1].copy()
    s = robot.structure
    assert s.arc_links and not singular_runs(s.kinds, s.joints, s.arc_mass)
    q[list(s.soft_vars)] = 0.0
    M = evaluate(robot, q, *case[2:])["M"]
    np.linalg.cholesky(M)
    eig = np.linalg.eigvalsh(M)
    assert eig[0] > 1e-10 * eig[-1], (eig, hj.describe(robot))
    assert singular_runs(s.kinds, s.joints)  # with chord-point mass, M would be singular here


@settings(SETTINGS, max_examples=9)
@given(cases(shapes=st.sampled_from(ARC_POOL), gravity_on=True))
def test_arc_mass_energy_balance_with_gravity(case):
    """Gravity on, arc mass: dE/dt = −q̇ᵀDq̇ + q̇ᵀ(Ap + JᵀF) at the state, and E = T + U conserved
    along a 0.2 s RK4 integration without damping and inputs (criteria of the tests above)."""
    assert np.any(case[0].gravity != 0) and case[0].structure.arc_links
    check_energy_rate(case)
    check_rk4_energy(case)
