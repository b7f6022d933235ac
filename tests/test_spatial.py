"""The spatial model (hyriso_jax.spatial_*): the planar robot as its special case, an independent
derivation (exponential-map kinematics and a numerical arc integral, tests/spatial_reference.py),
M SPD, Ṁ − 2C skew, energy balance and conservation, Y₂Θ₂, and bad input."""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import spatial_reference as ref

import hyriso_jax as hj
from hyriso_jax import dynamics as pdyn
from hyriso_jax import kinematics as pkin
from hyriso_jax import parameters as ppar
from hyriso_jax import spatial_dynamics as sd
from hyriso_jax import spatial_kinematics as sk
from hyriso_jax.config import ConfigError, load_robot, load_run
from hyriso_jax.robot import RobotError
from hyriso_jax.spatial_robot import SpatialLinkSpec, make_spatial_robot, planar_variables, spatial_from_planar

RNG = np.random.default_rng(20261224)


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


# ---------------------------------------------------------------------------------------------
# A spatial design exercising every feature: axes off the coordinate axes, an axial inertia, a
# revolute soft link, motors, m*, gravity; and its description for the independent derivation
# ---------------------------------------------------------------------------------------------
_LINKS = [
    dict(kind="rigid", axis=(0.0, 0.0, 1.0), length=0.7, mass=0.3, inertia=0.02, axial_inertia=0.004),
    dict(kind="rigid", axis=(0.2, 1.0, -0.1), length=0.9, mass=0.25, inertia=0.03, motor_mass=0.1),
    dict(kind="soft", axis=(1.0, 0.3, 0.0), length=0.8, mass=0.4, stiffness=0.05, damping=0.02, motor_mass=0.08),
    dict(kind="soft", axis=None, length=0.6, mass=0.35, stiffness=0.04, damping=0.03),
]
_MEE, _GRAVITY = 0.2, (0.5, -1.0, -9.81)


def _library_robot():
    specs = []
    for ln in _LINKS:
        rigid = ln["kind"] == "rigid"
        specs.append(SpatialLinkSpec(
            kind=ln["kind"], joint="revolute" if ln["axis"] is not None else "fixed", length=ln["length"],
            mass=ln["mass"], axis=ln["axis"], inertia=ln.get("inertia"), axial_inertia=ln.get("axial_inertia"),
            stiffness=ln.get("stiffness"), damping=ln.get("damping"), motor_mass=ln.get("motor_mass"),
            joint_group="motor" if ln["axis"] is not None else None, bending_group=None if rigid else "bend"))
    return make_spatial_robot(specs, {"motor": 1.5, "bend": 0.2}, _MEE, gravity=_GRAVITY, name="test_chain")


ROBOT = _library_robot()
REF = ref.Compiled(ref.make_chain(_LINKS, _MEE, _GRAVITY))
N = ROBOT.n_vars

# the library's functions, compiled once per module (the robot is a pytree argument)
tip_position, tip_jacobian = jax.jit(sk.tip_position), jax.jit(sk.tip_jacobian)
mass_matrix, coriolis_matrix = jax.jit(sd.mass_matrix), jax.jit(sd.coriolis_matrix)
gravity_vector, inverse_dynamics = jax.jit(sd.gravity_vector), jax.jit(sd.inverse_dynamics)
regressor, forward_dynamics = jax.jit(sd.spatial_regressor), jax.jit(sd.forward_dynamics)


def _states(k=3, scale=0.8, straight=True):
    """(q, q̇) pairs: the straight chain q = 0 (unless ``straight`` is False: there the test chain's
    M is singular, see test_mass_matrix_spd_and_skew_symmetry), then k random ones."""
    out = [jnp.zeros(N)] * straight + [jnp.asarray(scale * RNG.normal(size=N)) for _ in range(k)]
    return [(q, jnp.asarray(RNG.normal(size=N))) for q in out]


def test_variable_count_and_order():
    s = ROBOT.structure
    assert ref.n_vars(REF.chain) == N == 1 + 1 + 3 + 2
    assert s.joint_var == (0, 1, 2, -1) and s.bend_var == ((-1, -1), (-1, -1), (3, 4), (5, 6))


@pytest.mark.parametrize("state", range(4))
def test_against_the_exponential_map_derivation(state):
    """Tip, M, C, G and the inverse dynamics of the library equal the independent derivation
    (product of exponentials, Hessian of T with body-frame angular velocities, Christoffel sums)."""
    q, qd = _states()[state]
    np.testing.assert_allclose(tip_position(ROBOT, q), REF.tip(q), rtol=0, atol=1e-13)
    np.testing.assert_allclose(tip_jacobian(ROBOT, q), REF.tip_jacobian(q), rtol=0, atol=1e-12)
    M = np.asarray(mass_matrix(ROBOT, q))
    assert _rel(M, REF.mass_matrix(q)) < 1e-12
    assert _rel(coriolis_matrix(ROBOT, q, qd), REF.coriolis_matrix(q, qd)) < 1e-12
    assert _rel(gravity_vector(ROBOT, q), REF.gravity_vector(q)) < 1e-12
    v, a = jnp.asarray(RNG.normal(size=N)), jnp.asarray(RNG.normal(size=N))
    assert _rel(inverse_dynamics(ROBOT, q, qd, v, a), REF.inverse_dynamics(q, qd, v, a)) < 1e-12
    np.testing.assert_allclose(sd.kinetic_energy(ROBOT, q, qd), 0.5 * qd @ M @ qd, rtol=1e-13)


@pytest.mark.parametrize("bend", [(0.0, 0.0), (1e-9, -2e-9), (0.05, 0.08), (0.9, -1.7), (2.5, 2.0)])
def test_soft_segment_against_the_arc_integral(bend):
    """A soft segment's local tip is the arc integral ∫ R(s) e_z ds (Gauss–Legendre), across the
    series / closed-form switch and at zero bending."""
    L = 0.8
    R, c = sk.bend(jnp.asarray(bend[0]), jnp.asarray(bend[1]))
    np.testing.assert_allclose(L * np.asarray(c), ref.arc_tip(L, *bend), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(R) @ np.asarray(R).T, np.eye(3), atol=1e-15)
    # the tip frame's third axis is the arc's tangent at its end, d/dσ of the point at arc fraction σ
    tangent = jax.jacfwd(lambda sig: sig * sk.bend(sig * bend[0], sig * bend[1])[1])(jnp.asarray(1.0))
    np.testing.assert_allclose(np.asarray(R)[:, 2], np.asarray(tangent), atol=1e-13)


def test_smooth_at_zero_bending():
    """Second derivatives of the tip in (θx, θy) are finite at zero bending and agree with the
    exponential-map derivation there and just across the series switch."""
    hess = jax.jit(jax.jacfwd(jax.jacfwd(lambda q: sk.tip_position(ROBOT, q))))
    hess_ref = REF.tip_hessian
    for q in (jnp.zeros(N), jnp.zeros(N).at[3].set(0.0999).at[4].set(0.0), jnp.zeros(N).at[3].set(0.1001)):
        H = np.asarray(hess(q))
        assert np.all(np.isfinite(H))
        assert _rel(H, hess_ref(q)) < 1e-10


# ---------------------------------------------------------------------------------------------
# The planar robot as the special case
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("builder", [hj.paper_robot, hj.rsrrss_robot])
def test_planar_robot_is_the_special_case(builder):
    """Axes normal to the x–z plane and bending within it: on the in-plane variables the spatial
    model is the planar one (tip, J, M, C, G with gravity, Y₂, Θ₂) to 1e-12, planar (x, y) =
    spatial (x, z); the out-of-plane velocities are decoupled from the in-plane ones there."""
    planar = eqx.tree_at(lambda r: r.gravity, builder(), jnp.asarray([1.3, -9.81]))
    sp = spatial_from_planar(planar)
    idx = np.array(planar_variables(sp.structure))
    out = np.setdiff1d(np.arange(sp.n_vars), idx)
    n = planar.n_vars
    cols = [sp.structure.theta_names.index(k) for k in planar.structure.theta_names]
    np.testing.assert_array_equal(np.asarray(hj.theta(sp))[cols], np.asarray(hj.theta(planar)))
    for k in range(3):
        q, qd, v, a = (RNG.normal(size=n) * (0 if k == 0 and j == 0 else 1) for j in range(4))
        emb = lambda x: jnp.zeros(sp.n_vars).at[idx].set(jnp.asarray(x))  # noqa: E731
        Q, QD, V, A = map(emb, (q, qd, v, a))
        q, qd, v, a = map(jnp.asarray, (q, qd, v, a))
        tip = tip_position(sp, Q)
        assert _rel(tip[jnp.array([0, 2])], jax.jit(pkin.tip_position)(planar, q)) < 1e-12 and abs(float(tip[1])) < 1e-15
        J = tip_jacobian(sp, Q)
        assert _rel(J[np.ix_([0, 2], idx)], jax.jit(pkin.tip_jacobian)(planar, q)) < 1e-12
        M = np.asarray(mass_matrix(sp, Q))
        assert _rel(M[np.ix_(idx, idx)], jax.jit(pdyn.mass_matrix)(planar, q)) < 1e-12
        assert np.max(np.abs(M[np.ix_(idx, out)])) < 1e-14
        assert _rel(coriolis_matrix(sp, Q, QD)[np.ix_(idx, idx)], jax.jit(pdyn.coriolis_matrix)(planar, q, qd)) < 1e-12
        assert _rel(gravity_vector(sp, Q)[idx], jax.jit(pdyn.gravity_vector)(planar, q)) < 1e-12
        Y = regressor(sp, Q, QD, V, A)
        assert _rel(Y[np.ix_(idx, cols)], jax.jit(ppar.regressor)(planar, q, qd, v, a)) < 1e-12


def test_arc_mass_has_no_spatial_counterpart():
    arc = load_robot("robots/RSRRSS_arc")
    with pytest.raises(RobotError, match="mass_model = 'arc'"):
        spatial_from_planar(arc)


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------


def test_mass_matrix_spd_and_skew_symmetry():
    """M SPD at random states of the test chain and of the shipped spatial_2R2S, and at the
    latter's straight arm q = 0 (where the yaw moves only the axial inertia); Ṁ − 2C
    skew-symmetric.  (The test chain's soft link behind a revolute joint has, as in the planar
    model, a singular M when straight: its chord-centre mass does not move at first order under
    a joint turn undone by twice the bending.)"""
    mdot = jax.jit(lambda robot, q, qd: jax.jvp(lambda x: sd.mass_matrix(robot, x), (q,), (qd,))[1])
    for robot, straight in ((ROBOT, False), (hj.spatial_2r2s_robot(), True)):
        n = robot.n_vars
        for q in [jnp.zeros(n)] * straight + [jnp.asarray(RNG.normal(size=n)) for _ in range(3)]:
            M = np.asarray(mass_matrix(robot, q))
            np.testing.assert_allclose(M, M.T, atol=1e-15)
            assert np.linalg.eigvalsh(M).min() > 1e-6
            qd = jnp.asarray(RNG.normal(size=n))
            S = np.asarray(mdot(robot, q, qd)) - 2 * np.asarray(coriolis_matrix(robot, q, qd))
            np.testing.assert_allclose(S, -S.T, atol=1e-13)
    assert np.linalg.eigvalsh(np.asarray(mass_matrix(ROBOT, jnp.zeros(N)))).min() < 1e-12


def test_straight_yaw_moves_only_the_axial_inertia():
    """Without the axial inertia the straight arm's M is singular (the yaw moves no mass): the
    reason spatial_2R2S gives its base link one; and Θ₂ leaves out what never moves."""
    robot = hj.spatial_2r2s_robot().replace(Ia1=0.0)
    assert np.linalg.eigvalsh(np.asarray(mass_matrix(robot, jnp.zeros(6)))).min() < 1e-15
    names = hj.spatial_2r2s_robot().structure.theta_names
    assert "m1/a1" not in names and "I1/a1" not in names and "mm2/a1" not in names and "Ia1/a1" in names


def test_energy_balance_pointwise():
    """d(T + U)/dt along the forward dynamics equals the power q̇ᵀ(A p + Jᵀ F − D q̇)."""
    def energy(q, qd):
        return sd.kinetic_energy(ROBOT, q, qd) + sd.potential_energy(ROBOT, q)

    energy_rate = jax.jit(lambda q, qd, qdd: jax.jvp(energy, (q, qd), (qd, qdd))[1])
    for q, qd in _states(3, straight=False):
        p, F = jnp.asarray(RNG.normal(size=N)), jnp.asarray(RNG.normal(size=3))
        qdd = forward_dynamics(ROBOT, q, qd, p, F)
        dE = energy_rate(q, qd, qdd)
        power = qd @ (sd.actuator_gains(ROBOT) * p + tip_jacobian(ROBOT, q).T @ F - sd.damping_diagonal(ROBOT) * qd)
        np.testing.assert_allclose(dE, power, rtol=1e-11, atol=1e-12)


def test_energy_conserved_without_damping_or_input():
    """Free motion with gravity, no damping: T + U stays constant along an accurate solve."""
    robot = ROBOT.replace(d3=0.0, d4=0.0)

    def f(t, y, args):
        return (y[1], sd.forward_dynamics(robot, y[0], y[1], jnp.zeros(N)))

    q0, qd0 = jnp.asarray(0.5 * RNG.normal(size=N)), jnp.asarray(0.5 * RNG.normal(size=N))
    sol = diffrax.diffeqsolve(diffrax.ODETerm(f), diffrax.Tsit5(), 0.0, 1.0, 1e-3, (q0, qd0),
                              saveat=diffrax.SaveAt(ts=jnp.linspace(0.0, 1.0, 5)),
                              stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-11), max_steps=100_000)
    E = jax.jit(jax.vmap(lambda q, qd: sd.kinetic_energy(robot, q, qd) + sd.potential_energy(robot, q)))(*sol.ys)
    assert float(jnp.max(jnp.abs(E - E[0]))) < 1e-8 * max(1.0, float(jnp.abs(E[0])))
    assert float(jnp.max(jnp.abs(sol.ys[0][-1] - q0))) > 1e-2  # it did move


def test_regressor_times_theta_is_the_scaled_dynamics():
    """Y₂ Θ₂ = A⁻¹ (M a + C v + D v + K q + G) of the independent derivation."""
    th = hj.theta(ROBOT)
    gains = np.asarray(sd.actuator_gains(ROBOT))
    for q, qd in _states(2):
        v, a = jnp.asarray(RNG.normal(size=N)), jnp.asarray(RNG.normal(size=N))
        Y = regressor(ROBOT, q, qd, v, a)
        assert Y.shape == (N, ROBOT.structure.n_theta)
        assert _rel(Y @ th, REF.inverse_dynamics(q, qd, v, a) / gains) < 1e-12


def test_one_compile_serves_every_parameter_value():
    traces = []

    @jax.jit
    def mass(robot, q):
        traces.append(1)
        return sd.mass_matrix(robot, q)

    mass(ROBOT, jnp.zeros(N))
    mass(ROBOT.replace(m3=0.9, L2=1.4, Ia1=0.01), jnp.ones(N))
    assert len(traces) == 1


# ---------------------------------------------------------------------------------------------
# TOML and bad input
# ---------------------------------------------------------------------------------------------


def test_shipped_spatial_robot_loads_and_run_configs_take_it_with_3d_references(tmp_path):
    """A run config with a spatial robot: a planar reference is refused naming the allowed kinds,
    2D centres and forces are refused naming the field; the spatial file loads."""
    loaded = load_robot("robots/spatial_2R2S")
    assert loaded.structure == hj.spatial_2r2s_robot().structure and loaded.n_vars == 6
    assert loaded.describe().startswith("spatial robot 'spatial_2R2S'")
    run = tmp_path / "run.toml"
    robot_file = hj.builtin_robots.configs_dir() / "robots" / "spatial_2R2S.toml"
    head = f'robot = "{robot_file}"\nhorizon = 1.0\nq0 = [0, 0, 0, 0, 0, 0]\n[controller]\nkind = "adaptive"\n'
    run.write_text(head + '[reference]\nkind = "paper_circle"\n')
    with pytest.raises(ConfigError, match=r"reference\.kind: 'paper_circle' is a 2D reference and this robot's task "
                                          r"space is 3D; allowed: \['helix', 'setpoint', 'waypoints'\]"):
        load_run(run)
    helix = '[reference]\nkind = "helix"\ncenter = [0, 0, 3]\nradius = 0.5\nomega = 1.0\n'
    run.write_text(head + helix + '[disturbance]\nkind = "step"\nforce = [1.0, 0.0]\n')
    with pytest.raises(ConfigError, match=r"disturbance\.force: expected 3 numbers"):
        load_run(run)
    run.write_text(head + helix + '[obstacles]\ncenters = [[0.5, 1.0]]\nr = 0.1\nR = 0.2\npoints = [{link = 4, sigma = 1.0}]\n')
    with pytest.raises(ConfigError, match=r"obstacles\.centers\[0\]: expected 3 numbers"):
        load_run(run)
    run.write_text(head + helix)
    sc = load_run(run).scenario
    assert isinstance(sc.plant, hj.SpatialRobot) and isinstance(sc.reference, hj.Helix)
    np.testing.assert_array_equal(sc.reference(jnp.asarray(0.0)), [0.0, 0.5, 3.0])
    planar = tmp_path / "planar.toml"
    planar.write_text('robot = "paper_2R2S"\nhorizon = 1.0\nq0 = [0, 0, 0, 0]\n[controller]\nkind = "adaptive"\n' + helix)
    with pytest.raises(ConfigError, match=r"'helix' is a 3D reference and this robot's task space is 2D"):
        load_run(planar)
    bad = tmp_path / "bad.toml"
    bad.write_text('space = "3d"\n[groups]\na = 1.0\n[[links]]\nkind = "rigid"\njoint = "fixed"\nlength = 1\nmass = 1\n')
    with pytest.raises(ConfigError, match=r"space: unknown '3d'; allowed: \['planar', 'spatial'\]"):
        load_robot(bad)


def _spec(**kw):
    base = dict(kind="rigid", joint="revolute", length=1.0, mass=1.0, axis=(0, 1, 0), inertia=0.1, joint_group="g")
    base.update(kw)
    return SpatialLinkSpec(**base)


@pytest.mark.parametrize("kw, gravity, message", [
    (dict(axis=(0, 0, 0)), None, r"links\[0\]\.axis: must be a non-zero vector"),
    (dict(axis=(0, 1)), None, r"links\[0\]\.axis: expected 3 numbers"),
    (dict(axis=(0, float("nan"), 1)), None, r"links\[0\]\.axis\[1\]: must be finite"),
    (dict(axis=None), None, r"links\[0\]\.axis: missing"),
    (dict(joint="fixed", joint_group=None), None, r"links\[0\]\.axis: a fixed joint has none"),
    (dict(inertia=None), None, r"links\[0\]\.inertia: missing"),
    (dict(kind="soft", stiffness=0.1, damping=0.1, bending_group="g"), None, r"links\[0\]\.inertia: a soft segment"),
    (dict(length=float("inf")), None, r"links\[0\]\.length: must be finite"),
    (dict(mass=0.0), None, r"links\[0\]\.mass: must be > 0"),
    (dict(kind="bendy"), None, r"links\[0\]\.kind: unknown link kind 'bendy'; allowed: \['rigid', 'soft'\]"),
    ({}, (0.0, -9.81), r"gravity: expected 3 numbers"),
])
def test_bad_input_names_the_field(kw, gravity, message):
    with pytest.raises(RobotError, match=message):
        make_spatial_robot([_spec(**kw)], {"g": 1.0}, gravity=gravity or (0.0, 0.0, 0.0))
