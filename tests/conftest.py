"""Shared fixtures for the model-layer tests.

float64 and XLA:CPU loop kernels are switched on here (never on importing the library).  Compiled functions are shared: each
``jax.jit`` object is created once and, because a robot's structure is static and its numbers are
leaves, compiles once per robot *structure* however many parameter values are used.
The plain-autodiff reference quantities (Hessian of T, Christoffel symbols of M, gradients of the
energies) are computed for a batch of random states in ONE jitted, vmapped function per design and
shared by test_dynamics.py and test_parameters.py; the paper robot's library outputs at the
reference state and at 60 random states come from one more (used by the kinematics, dynamics,
regressor and sympy tests).
"""

import jax

from hyriso_jax.xla_flags import enable_cpu_loop_kernels

jax.config.update("jax_enable_x64", True)
enable_cpu_loop_kernels()  # as the CLI and the experiments do (before the first computation)

import functools  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.dynamics import gravity_energy  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Published numbers (the issue / the paper) and shared/design/reference_values.md
# ---------------------------------------------------------------------------------------------
Q0 = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])

REFERENCE = dict(
    q=Q0,
    qd=np.array([0.3, -0.2, 0.5, -0.4]),
    v=np.array([0.1, 0.2, -0.3, 0.4]),
    a=np.array([-0.5, 0.25, 0.75, -1.0]),
    h_paper=np.array([-0.842928, 3.503590]),  # the issue, 6 decimals
    h=np.array([-0.842928085, 3.5035900465]),
    J=np.array(
        [
            [3.5035900465, 2.5228047661, 1.3395543702, 0.3980633401],
            [0.842928085, 0.6478377629, -0.2532839871, -0.2769942123],
        ]
    ),
    M=np.array(
        [
            [12.4619836979, 8.0955187062, 2.8122689859, 0.5282550713],
            [8.0955187062, 5.4990537144, 1.9229037069, 0.3583853051],
            [2.8122689859, 1.9229037069, 0.9158543718, 0.246576742],
            [0.5282550713, 0.3583853051, 0.246576742, 0.0887805317],
        ]
    ),
    C=np.array(
        [
            [-0.4242617015, -0.2340248336, -0.4299635963, -0.2029541522],
            [-0.4426697571, -0.2524328893, -0.3444326688, -0.148420272],
            [0.2081019731, 0.1387606186, 0.0170835589, -0.0360600514],
            [0.1632660689, 0.110342551, 0.0585239539, 0.0020785773],
        ]
    ),
    Y2=np.array(
        [
            [-0.125, -0.5, -0.5, -0.8872595264, -0.25, -1.6087408763, 0.0, -1.8941332399, 0.0,
             -2.0347822636, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, -0.2865063509, -0.25, -0.9762781009, 0.0, -1.3340671569, 0.0,
             -1.4780692976, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.1608562264, 0.0, -0.4410886522, 0.0,
             -0.5963576338, -0.3, 0.6283185307],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0555288978, 0.0, -0.1135603393, 0.4,
             1.0471975512],
        ]
    ),
    Y2_theta=np.array([-1.3337946116, -0.8199976556, -4.5223174061, -0.0529389618]),
    theta=np.array([0.15, 0.0125, 0.05, 0.15, 0.0125, 0.255, 5.1, 0.255, 5.1, 0.125, 2.5, 0.5, 0.3]),
    theta_names=(
        "m1/a1", "I1/a1", "mm2/a1", "m2/a1", "I2/a1", "m3/a1", "m3/a2",
        "m4/a1", "m4/a2", "m*/a1", "m*/a2", "d/a2", "k/a2",
    ),
    theta_bound=7.5753,  # ||0.05 * 1 - Theta2||, 4 decimals
)

BUILTINS = {"paper_2R2S": hj.paper_robot, "RSRRSS": hj.rsrrss_robot, "RRRRSS": hj.rrrrss_robot}
GRAVITY = jnp.array([0.3, -9.81])
N_STATES = 16  # random states per design for the property tests


@pytest.fixture(scope="session")
def ref():
    return REFERENCE


def with_gravity(robot, g=GRAVITY):
    """The robot with a gravity vector (gravity is a leaf, so no recompilation)."""
    return eqx.tree_at(lambda r: r.gravity, robot, jnp.asarray(g, robot.gravity.dtype))


def random_states(robot, n, seed, scale=1.5, zero_soft=0):
    """``n`` seeded random (q, qd, v, a); the first ``zero_soft`` states have θ = 0 exactly on
    every soft variable."""
    rng = np.random.default_rng(seed)
    alpha = robot.n_vars
    q, qd, v, a = (rng.uniform(-scale, scale, (n, alpha)) for _ in range(4))
    soft = list(robot.structure.soft_vars)
    for i in range(min(zero_soft, n)):
        q[i, soft] = 0.0
    return tuple(jnp.asarray(x) for x in (q, qd, v, a))


@pytest.fixture(scope="session", params=list(BUILTINS))
def builtin_name(request):
    return request.param


def _christoffel(dM, qd):
    """C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k, with dM[i, j, k] = dM_ij/dq_k."""
    gamma = 0.5 * (dM + jnp.einsum("ikj->ijk", dM) - jnp.einsum("jki->ijk", dM))
    return jnp.einsum("ijk,k->ij", gamma, qd)


# forward_dynamics is compiled into the plain fixture for these designs only: its unrolled Cholesky
# makes it the most expensive function to compile (RSRRSS, α = 9: ~4 s), and RSRRSS's M is
# singular at θ = 0 (see test_dynamics.test_mass_matrix_positive_definite_with_straight_soft_links).
FD_DESIGNS = ("paper_2R2S", "RRRRSS")


def _plain_autodiff(robot, q, qd, v, a, p, force):
    """Library outputs next to their plain-autodiff definitions at one state."""

    M_ad = jax.hessian(hj.kinetic_energy, argnums=2)(robot, q, qd)  # Hessian of T in qd
    dM = jax.jacfwd(hj.mass_matrix, argnums=1)(robot, q)
    Mdot = dM @ qd  # = jax.jvp of mass_matrix along qd (one jacfwd serves Ṁ and the Christoffel symbols)
    C_ad = _christoffel(dM, qd)
    dTdq = jax.grad(hj.kinetic_energy, argnums=1)(robot, q, qd)
    G_ad = jax.grad(gravity_energy, argnums=1)(robot, q)
    tau = M_ad @ a + C_ad @ v + hj.damping_matrix(robot) @ v + hj.stiffness_matrix(robot) @ q + G_ad
    out = dict(M_ad=M_ad, Mdot=Mdot, C_ad=C_ad, dTdq=dTdq, G_ad=G_ad, tau=tau)

    M_terms, bias = hj.dynamics_terms(robot, q, qd)
    inv_dyn = hj.inverse_dynamics(robot, q, qd, v, a)
    upright = eqx.tree_at(lambda r_: r_.gravity, robot, jnp.array([0.0, -9.81], robot.gravity.dtype))
    out.update(
        M=hj.mass_matrix(robot, q),
        C=hj.coriolis_matrix(robot, q, qd),
        G=hj.gravity_vector(robot, q),
        G_upright=hj.gravity_vector(upright, q),  # gravity along −y only
        D=hj.damping_matrix(robot),
        K=hj.stiffness_matrix(robot),
        A=hj.actuator_matrix(robot),
        T=hj.kinetic_energy(robot, q, qd),
        U=hj.potential_energy(robot, q),
        Ug=gravity_energy(robot, q),
        h=hj.tip_position(robot, q),
        x=hj.body_points(robot, q),
        U_grad=jax.grad(hj.potential_energy, argnums=1)(robot, q),
        J_ad=jax.jacfwd(hj.tip_position, argnums=1)(robot, q),
        J=hj.tip_jacobian(robot, q),
        inv_dyn=inv_dyn,
        tau0=inv_dyn / hj.actuator_gains(robot),
        M_terms=M_terms,
        bias=bias,
        Y2=hj.regressor(robot, q, qd, v, a),
        theta=hj.theta(robot),
    )
    if robot.structure.name in FD_DESIGNS:
        out["qdd"] = hj.forward_dynamics(robot, q, qd, p, force)
    return out


_plain_batch = jax.jit(jax.vmap(_plain_autodiff, in_axes=(None, 0, 0, 0, 0, 0, 0)))

STRAIGHT = slice(0, 3)  # plain states 0, 1: random with every soft θ = 0; 2: q = 0, q̇ = 0
BENT = slice(3, None)  # random, every θ ≠ 0


def _plain_states(name):
    """(q, q̇, v, a, p, F) of the plain fixture: N_STATES states (see STRAIGHT, BENT); for the paper
    robot the states of paper_lib follow (one batch shape per structure: one compile)."""
    robot = BUILTINS[name]()
    q, qd, v, a = (np.array(x) for x in random_states(robot, N_STATES, seed=1234, zero_soft=3))
    q[2] = 0.0
    qd[2] = 0.0
    if name == "paper_2R2S":
        q, qd, v, a = (np.concatenate([x, y]) for x, y in zip((q, qd, v, a), _paper_states()))
    rng = np.random.default_rng(99)
    p = rng.uniform(-1, 1, q.shape)
    force = rng.uniform(-2, 2, (q.shape[0], 2))
    return q, qd, v, a, p, force


def _run_plain(robot, states):
    return {k: np.asarray(x) for k, x in _plain_batch(robot, *(jnp.asarray(x) for x in states)).items()}


@functools.cache
def _plain_results(name):
    robot = with_gravity(BUILTINS[name]())
    states = _plain_states(name)
    first = slice(0, N_STATES)
    out = {k: x[first] for k, x in _run_plain(robot, states).items()}
    # The plain-autodiff τ is linear in the physical parameters: evaluated with values = e_k it
    # is ∂τ/∂φ_k (same structure, so the compiled function is reused; only τ, Y₂ are used from it).
    n_params = robot.values.shape[0]
    cols, regs = [], []
    for k in range(n_params):
        unit = eqx.tree_at(lambda r: r.values, robot, jnp.asarray(np.eye(n_params)[k]))
        res = _run_plain(unit, states)
        cols.append(res["tau"][first])
        regs.append(res["Y2"][first])
    out["dtau_dvalues"] = np.stack(cols, axis=-1)  # (N_STATES, n, n_params)
    out["Y2_unit"] = np.stack(regs)  # Y₂ of the unit-value robots: (n_params, N_STATES, n, β)
    out.update(robot=robot, **dict(zip(("q", "qd", "v", "a", "p", "force"), (x[first] for x in states))))
    return out


@pytest.fixture(scope="session")
def plain(builtin_name):
    """Library outputs and plain-autodiff references for N_STATES states of one design, gravity
    on: STRAIGHT states (every soft θ = 0 exactly; state 2 is q = 0 at rest) and BENT ones."""
    return _plain_results(builtin_name)


# ---------------------------------------------------------------------------------------------
# The paper robot: library outputs at the reference state and at many random states
# ---------------------------------------------------------------------------------------------
N_PAPER_RANDOM = 60

# random physical parameters for the paper's structure (lengths, masses, gains, gravity)
RANDOM_PAPER_PARAMS = dict(L=(0.7, 1.3, 0.9, 1.1), m=(0.4, 0.2, 0.6, 0.35), I=(0.03, 0.015), mm=0.17,
                           mstar=0.4, k=0.08, d=0.02, a1=1.7, a2=0.3, g=(0.4, -9.81))


def robot_from_paper_params(P):
    """The paper's structure with the parameters of a sympy_reference-style dict."""
    robot = hj.paper_robot()
    named = {f"L{i + 1}": P["L"][i] for i in range(4)}
    named.update({f"m{i + 1}": P["m"][i] for i in range(4)})
    named.update(I1=P["I"][0], I2=P["I"][1], mm2=P["mm"], k=P["k"], d=P["d"], a1=P["a1"], a2=P["a2"])
    named["m*"] = P["mstar"]
    return with_gravity(robot.replace(**named), P["g"])


def _paper_states():
    """State 0: the reference state of reference_values.md; then N_PAPER_RANDOM random states,
    the first 6 with θ3 = θ4 = 0, the next 4 with θ3 = 0, the next 4 with θ4 = 0 (exactly)."""
    rng = np.random.default_rng(2024)
    q, qd, v, a = (rng.uniform(-2.0, 2.0, (N_PAPER_RANDOM, 4)) for _ in range(4))
    q[:6, 2:] = 0.0
    q[6:10, 2] = 0.0
    q[10:14, 3] = 0.0
    ref = [REFERENCE[k][None] for k in ("q", "qd", "v", "a")]
    return tuple(np.concatenate([r, x]) for r, x in zip(ref, (q, qd, v, a)))


@functools.cache
def _paper_results():
    robots = dict(
        paper=hj.paper_robot(),
        gravity=with_gravity(hj.paper_robot()),
        random=robot_from_paper_params(RANDOM_PAPER_PARAMS),
    )
    all_states = _plain_states("paper_2R2S")
    rest = slice(N_STATES, None)
    outputs = {k: {n: x[rest] for n, x in _run_plain(r, all_states).items()} for k, r in robots.items()}
    return dict(states=tuple(x[rest] for x in all_states[:4]), robots=robots, outputs=outputs)


@pytest.fixture(scope="session")
def paper_lib():
    """The paper robot's library outputs (h, J, M, C, G, T, U, U_g, Y2, A⁻¹τ, Θ₂, …) at the
    reference state (index 0) and N_PAPER_RANDOM random states, for three parameter sets (paper;
    paper + gravity; random parameters + gravity), from the plain fixture's compiled function."""
    return _paper_results()


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's compiled programs after each test module.  The suite compiles hundreds of
    closed loops in one process; a CI run crashed (segfault inside XLA's compile, at 89 %) with
    them all kept alive.  Modules share compiled functions through their own fixtures."""
    yield
    jax.clear_caches()


def assert_same_results(a: dict, b: dict, keys, rows_a=slice(None), rows_b=slice(None), rtol=1e-12):
    """Per-sample equality of two flattened result dicts: integers, booleans and status
    exactly; floats to ``rtol`` of each quantity's scale (its largest finite magnitude), since
    a different batch width may reassociate floating-point sums (NaN == NaN, inf == inf)."""
    for k in keys:
        xa, xb = np.asarray(a[k])[rows_a], np.asarray(b[k])[rows_b]
        assert xa.shape == xb.shape, k
        if np.issubdtype(xa.dtype, np.floating):
            finite = np.abs(xb[np.isfinite(xb)])
            scale = finite.max() if finite.size else 0.0
            np.testing.assert_allclose(xa, xb, rtol=rtol, atol=rtol * scale + 1e-300, equal_nan=True, err_msg=k)
        else:
            np.testing.assert_array_equal(xa, xb, err_msg=k)
