"""Soft links with arc mass (``mass_model = "arc"``) against an independent derivation.

* The closed forms of :mod:`hyriso_jax.arc` (centroid offset H(θ), relative inertia Q(θ))
  against the defining integrals (Gauss-Legendre sums of the arc's points) and, with their first
  two derivatives, against 200-digit mpmath at θ = 0, near it, at the series switch and beyond.
* M, C, G, T and Y₂Θ₂ of arc-mass designs (the Fig. 1 designs, the paper's layout, a mixed
  chord/arc chain; gravity on) against ``tests/arc_reference.py``: plain numpy, the exact
  kinetic energy ∫ ½ ρ |ẋ(s)|² ds of the deforming arcs by quadrature of per-point Jacobians
  written independently (no chord factor, no series), C from its Christoffel symbols.
* Regularity: M positive definite at θ = 0 for every arc-mass design (the chord-point RSRRSS is
  singular there).
* The TOML key: default, allowed values, errors naming the field.
"""

import copy
import functools
import tomllib

import arc_reference as ar
import equinox as eqx
import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest

import hyriso_jax as hj
from hyriso_jax import arc
from hyriso_jax.builtin_robots import configs_dir
from hyriso_jax.config import ConfigError, load_robot, robot_from_dict
from hyriso_jax.xla_flags import compiler_options

GRAVITY = (0.3, -9.81)


def _tables(name: str) -> dict:
    with (configs_dir() / "robots" / f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)


def _arc_tables(name: str, gravity=GRAVITY) -> dict:
    """A packaged robot's tables with every soft link's mass along its arc, gravity on."""
    d = copy.deepcopy(_tables(name))
    for ln in d["links"]:
        if ln["kind"] == "soft":
            ln["mass_model"] = "arc"
    d["name"] = f"{d['name']}_arc"
    d["gravity"] = list(gravity)
    return d


def _mixed_tables() -> dict:
    """rigid (revolute), soft chord point (revolute), soft arc (fixed), soft arc (revolute); no
    shared parameters, no motors, m* at the tip; random-looking numbers."""
    return dict(
        name="mixed", end_effector_mass=0.17, gravity=[-1.3, -9.0], groups={"a": 1.7, "b": 0.3, "c": 0.45},
        links=[
            dict(kind="rigid", joint="revolute", length=0.9, mass=0.4, inertia=0.031, joint_group="a"),
            dict(kind="soft", joint="revolute", length=0.7, mass=0.35, stiffness=0.04, damping=0.02,
                 joint_group="a", bending_group="b"),
            dict(kind="soft", joint="fixed", length=1.1, mass=0.6, stiffness=0.07, damping=0.01,
                 bending_group="c", mass_model="arc"),
            dict(kind="soft", joint="revolute", length=0.5, mass=0.25, stiffness=0.02, damping=0.03,
                 joint_group="a", bending_group="b", mass_model="arc"),
        ])


DESIGNS = {
    "RSRRSS_arc": lambda: _arc_tables("RSRRSS"),
    "RRRRSS_arc": lambda: _arc_tables("RRRRSS"),
    "paper_2R2S_arc": lambda: _arc_tables("paper_2R2S"),
    "mixed": _mixed_tables,
}


# ---------------------------------------------------------------------------------------------
# the closed forms
# ---------------------------------------------------------------------------------------------

def _quadrature_factors(theta: float, n: int = 60):
    """(H, Q_φφ, Q_φθ, Q_θθ) from their definitions, by Gauss-Legendre sums: the arc of unit
    length in complex form r(σ) = ∫₀^σ e^{i t θ} dt (heading 0 at the base, turning by θ),
    centroid c = ∫ r dσ, F = r − c; Q_φφ = ∫|F|², Q_φθ = ∫ Re(conj(iF) ∂θF), Q_θθ = ∫ |∂θF|²
    (∂θ r = ∫₀^σ i t e^{i t θ} dt); H the centroid's offset from the chord centre, normal to it."""
    x, w = np.polynomial.legendre.leggauss(n)
    s, ws = 0.5 * (x + 1), 0.5 * w
    t = s[:, None] * s[None, :]  # inner nodes over [0, σ]
    wt = s[:, None] * ws[None, :]
    e = np.exp(1j * t * theta)
    r = np.sum(wt * e, axis=1)
    dr = np.sum(wt * 1j * t * e, axis=1)
    c, dc = np.sum(ws * r), np.sum(ws * dr)
    F, dF = r - c, dr - dc
    qpp = np.sum(ws * np.abs(F) ** 2)
    qpt = np.sum(ws * np.real(np.conj(1j * F) * dF))
    qtt = np.sum(ws * np.abs(dF) ** 2)
    # the chord runs along e^{iθ/2}; its normal n = i e^{iθ/2} in this complex form
    tip = np.sum(ws * np.exp(1j * s * theta))  # r(1)
    H = np.real(np.conj(1j * np.exp(1j * theta / 2)) * (c - tip / 2))
    return H, qpp, qpt, qtt


@pytest.mark.parametrize("theta", [0.0, 1e-6, 0.3, -1.2, 2.9, 3.1, -4.5, 7.0])
def test_arc_factors_are_the_defining_integrals(theta):
    H, qpp, qpt, qtt = _quadrature_factors(theta)
    got = [float(arc.centroid_offset_factor(jnp.asarray(theta)))] + [float(x) for x in arc.inertia_factors(jnp.asarray(theta))]
    np.testing.assert_allclose(got, [H, qpp, qpt, qtt], rtol=1e-13, atol=1e-15)


def _mp_closed_forms():
    return dict(
        H=lambda t: (t * mpmath.cos(t / 2) - 2 * mpmath.sin(t / 2)) / t**2,
        pp=lambda t: (t**2 - 2 + 2 * mpmath.cos(t)) / t**4,
        tt=lambda t: (t**4 + 12 * t * mpmath.sin(t) + 24 * mpmath.cos(t) - 24) / (3 * t**6),
    )


def test_arc_factors_and_derivatives_against_mpmath():
    """Values and first two derivatives (jax.grad through the library's branches) to 1e-13 of
    their size, at θ = 0 (limits), near it, on both sides of the series switch and beyond."""
    lib = dict(H=arc.centroid_offset_factor, pp=lambda t: arc.inertia_factors(t)[0], tt=lambda t: arc.inertia_factors(t)[2])
    grid = [0.0, 1e-9, 1e-4, 0.1, 1.0, 2.5, arc._SERIES_BELOW * (1 - 1e-9), arc._SERIES_BELOW,
            arc._SERIES_BELOW * (1 + 1e-9), -3.7, 5.0, 12.0, 40.0]
    with mpmath.workdps(200):
        for name, f_mp in _mp_closed_forms().items():
            derivs = [lib[name], jax.grad(lib[name]), jax.grad(jax.grad(lib[name]))]
            scale = [abs(mpmath.diff(f_mp, mpmath.mpf("0.5"), o)) for o in range(3)]
            for x in grid:
                for o in range(3):
                    # the limit at 0: at a point 1e-20 away (the closed forms cancel 120 of the 200 digits)
                    ref = mpmath.diff(f_mp, mpmath.mpf(x) if x else mpmath.mpf("1e-20"), o)
                    got = float(derivs[o](jnp.asarray(x)))
                    tol = 1e-13 * float(max(scale[o], abs(ref), 1e-3 * scale[0]))
                    assert abs(got - float(ref)) <= tol, (name, o, x, got, float(ref))


# ---------------------------------------------------------------------------------------------
# arc-mass designs against the independent reference
# ---------------------------------------------------------------------------------------------

# the library's compile options (XLA's older CPU emitters: a markedly faster compile, same results)
@functools.partial(jax.jit, compiler_options=compiler_options() or None)
@functools.partial(jax.vmap, in_axes=(None, 0, 0, 0, 0))
def _library(robot, q, qd, v, a):
    """M, C, G, T (each its own code path) and Y₂Θ₂ (the closed loop's: the parameter forces that
    also give its bias C q̇ + D q̇ + K q + G)."""
    return dict(
        M=hj.mass_matrix(robot, q), C=hj.coriolis_matrix(robot, q, qd), G=hj.gravity_vector(robot, q),
        T=hj.kinetic_energy(robot, q, qd), Y2theta=hj.regressor(robot, q, qd, v, a) @ hj.theta(robot),
    )


def _states(robot, n=7, seed=3):
    """n random (q, q̇, v, a); θ = 0 exactly in states 0, 1 (state 0: q = 0); state 2 bent beyond
    the series switch (|θ| = 3.6)."""
    rng = np.random.default_rng(seed)
    q, qd, v, a = (rng.uniform(-2.0, 2.0, (n, robot.n_vars)) for _ in range(4))
    soft = list(robot.structure.soft_vars)
    q[0] = 0.0
    q[1, soft] = 0.0
    q[2, soft] = 3.6 * np.sign(rng.uniform(-1, 1, len(soft)))
    return q, qd, v, a


@functools.cache
def _compared(name):
    tables = DESIGNS[name]()
    robot = robot_from_dict(tables)
    chain = ar.chain_from_tables(tables)
    q, qd, v, a = _states(robot)
    lib = {k: np.asarray(x) for k, x in _library(robot, *(jnp.asarray(x) for x in (q, qd, v, a))).items()}
    ref = [ar.dynamics(chain, q[i], qd[i]) for i in range(len(q))]
    ref = {k: np.array([r[k] for r in ref]) for k in ("M", "C", "G", "T", "D", "K", "gains")}
    ref["scaled"] = np.array([ar.scaled_dynamics(chain, *(x[i] for x in (q, qd, v, a))) for i in range(len(q))])
    return robot, (q, qd, v, a), lib, ref


def _close(actual, desired, tol=1e-12, what=""):
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=tol * scale, err_msg=what)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_arc_design_matches_independent_reference(name):
    robot, (q, qd, v, a), lib, ref = _compared(name)
    assert robot.structure.arc_links, "the design must have arc-mass links"
    assert np.any(robot.gravity != 0)
    for key in ("M", "C", "G", "T"):
        _close(lib[key], ref[key], what=f"{name}: {key}")
    # the scaled dynamics through Y₂ Θ₂ (eq. 5) against the reference's A⁻¹(M a + C v + D v + K q + G)
    _close(lib["Y2theta"], ref["scaled"], what=f"{name}: Y2 Theta2")
    np.testing.assert_array_equal(np.asarray(hj.actuator_gains(robot)), ref["gains"][0])


def test_reference_quadrature_converged():
    """The reference's Gauss-Legendre sums (24 nodes over σ and over t) equal those with 48 to
    1e-14, bent beyond the series switch: the comparison above is with the exact integrals."""
    tables = DESIGNS["mixed"]()
    chain = ar.chain_from_tables(tables)
    rng = np.random.default_rng(7)
    q, qd = rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6)
    q[[2, 3, 5]] = [3.6, -4.0, 2.5]  # the bending angles
    coarse, fine = ar.dynamics(chain, q, qd), ar.dynamics(chain, q, qd, n_t=48, n_sigma=48)
    for key in ("M", "C", "G"):
        _close(coarse[key], fine[key], tol=1e-14, what=key)
    # and fewer nodes are visibly worse: the sums do depend on the node count
    rough = ar.dynamics(chain, q, qd, n_t=4, n_sigma=4)
    assert np.max(np.abs(rough["M"] - fine["M"])) > 1e-6


def test_the_reference_sees_the_arc():
    """The arc model is not the chord-point model (the reference tells them apart), and the Θ₂
    layout is the same for both: the arc's inertia is its mass times known functions of L and
    θ, so every arc term enters through the columns of its m/a_g (no new entries)."""
    for base in ("RSRRSS", "paper_2R2S"):
        arc_t = _arc_tables(base)
        chord_t = dict(copy.deepcopy(_tables(base)), gravity=list(GRAVITY))
        q = np.linspace(-0.7, 0.9, sum(1 for _ in ar.chain_from_tables(chord_t).gains))
        M_arc = ar.dynamics(ar.chain_from_tables(arc_t), q, q)["M"]
        M_chord = ar.dynamics(ar.chain_from_tables(chord_t), q, q)["M"]
        assert np.max(np.abs(M_arc - M_chord)) > 1e-3
        r_arc, r_chord = robot_from_dict(arc_t), robot_from_dict(chord_t)
        assert r_arc.structure.theta_names == r_chord.structure.theta_names
        np.testing.assert_array_equal(np.asarray(hj.theta(r_arc)), np.asarray(hj.theta(r_chord)))


# ---------------------------------------------------------------------------------------------
# regularity
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(DESIGNS))
def test_arc_design_mass_matrix_positive_definite_with_straight_soft_links(name):
    """States 0 (q = 0) and 1 (random joints, θ = 0): M symmetric positive definite, and its
    smallest eigenvalue well away from roundoff (cond(M) < 1e7)."""
    _, _, lib, ref = _compared(name)
    for i in (0, 1):
        M = lib["M"][i]
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15 * np.max(np.abs(M)))
        np.linalg.cholesky(M)
        eig = np.linalg.eigvalsh(M)
        assert eig[0] > 1e-7 * eig[-1], (name, i, eig)
        np.testing.assert_allclose(eig, np.linalg.eigvalsh(ref["M"][i]), rtol=1e-10)


def test_fig1_designs_regular_with_arc_mass_only():
    """The packaged Fig. 1 designs at q = 0: RSRRSS with chord-point mass is singular (its known
    null motion), with arc mass regular; RRRRSS regular with either."""
    cond = {}
    for name in ("RSRRSS", "RSRRSS_arc", "RRRRSS", "RRRRSS_arc"):
        robot = load_robot(f"robots/{name}")
        assert bool(robot.structure.arc_links) == name.endswith("_arc")
        cond[name] = np.linalg.cond(np.asarray(hj.mass_matrix(robot, jnp.zeros(robot.n_vars))))
    assert cond["RSRRSS"] > 1e16 and cond["RSRRSS_arc"] < 1e6 and cond["RRRRSS_arc"] < 1e5, cond
    robot = load_robot("robots/RSRRSS_arc")
    qdd = hj.forward_dynamics(robot, jnp.zeros(9), jnp.zeros(9), jnp.ones(9))
    assert np.all(np.isfinite(np.asarray(qdd)))


# ---------------------------------------------------------------------------------------------
# the TOML key
# ---------------------------------------------------------------------------------------------

def test_mass_model_default_is_chord_point():
    tables = _tables("paper_2R2S")
    explicit = copy.deepcopy(tables)
    for ln in explicit["links"]:
        if ln["kind"] == "soft":
            ln["mass_model"] = "chord_point"
    a, b = robot_from_dict(tables), robot_from_dict(explicit)
    assert a.structure == b.structure == hj.paper_robot().structure
    assert a.structure.arc_mass == () and "arc_mass" not in repr(a.structure)
    arc_robot = robot_from_dict(_arc_tables("paper_2R2S"))
    assert arc_robot.structure.arc_mass == (False, False, True, True)
    assert arc_robot.structure != a.structure and "arc_mass" in repr(arc_robot.structure)


@pytest.mark.parametrize("link,value,message", [
    (2, "distributed", "links[2].mass_model: unknown mass model 'distributed'; allowed: ['chord_point', 'arc']"),
    (3, 1, "links[3].mass_model: unknown mass model 1; allowed: ['chord_point', 'arc']"),
    (0, "arc", "links[0].mass_model: only soft links have mass_model"),
])
def test_mass_model_refused(link, value, message):
    tables = copy.deepcopy(_tables("paper_2R2S"))
    tables["links"][link]["mass_model"] = value
    with pytest.raises(ConfigError) as exc:
        robot_from_dict(tables, "robot.toml")
    assert message in str(exc.value)
    with pytest.raises(hj.RobotError, match=r"mass_model"):
        hj.make_robot([hj.LinkSpec(**ln) for ln in tables["links"]], tables["groups"],
                      tables["end_effector_mass"], tables["shared"])


def test_arc_mass_is_static_and_values_are_leaves():
    """The mass model is structure (static); changing a mass or a length of an arc link does not
    retrace, and moves M as the reference says."""
    robot = load_robot("robots/RRRRSS_arc")
    f = jax.jit(hj.mass_matrix)
    q = jnp.linspace(-0.5, 0.6, robot.n_vars)
    f(robot, q)
    heavier = eqx.tree_at(lambda r: r.lengths, robot, robot.lengths.at[5].set(1.1)).replace(m6=0.7)
    M = np.asarray(f(heavier, q))
    assert f._cache_size() == 1
    tables = _tables("RRRRSS_arc")
    tables["links"][5].update(length=1.1, mass=0.7)
    _close(M, ar.dynamics(ar.chain_from_tables(tables), np.asarray(q), np.asarray(q))["M"])
