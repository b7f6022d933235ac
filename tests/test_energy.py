"""Energy balance along free motions of the paper robot (diffrax, tight tolerances).

The ODE state is (q, q̇, W) with Ẇ = q̇ᵀ D q̇ (the dissipated energy), and q̈ =
hj.forward_dynamics(robot, q, q̇, 0).  One compiled solve serves all three cases, because they
differ only in parameter values (leaves): no stiffness/damping/gravity (T conserved), gravity on
(T + U conserved), stiffness and damping on with gravity (E(t) − E(0) = −W(t)).
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import REFERENCE, with_gravity

import hyriso_jax as hj

T_END = 5.0
TS = jnp.linspace(0.0, T_END, 26)


def _vector_field(t, y, robot):
    q, qd, _ = y
    qdd = hj.forward_dynamics(robot, q, qd, jnp.zeros_like(q))
    dissipation = jnp.sum(hj.damping_matrix(robot).diagonal() * qd**2)
    return qd, qdd, dissipation


@jax.jit
def _solve(robot, q0, qd0):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field),
        diffrax.Dopri8(),
        t0=0.0,
        t1=T_END,
        dt0=1e-3,
        y0=(q0, qd0, jnp.zeros((), q0.dtype)),
        args=robot,
        saveat=diffrax.SaveAt(ts=TS),
        stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-12),
        max_steps=200_000,
        throw=False,
    )
    q, qd, w = sol.ys
    T = jax.vmap(hj.kinetic_energy, in_axes=(None, 0, 0))(robot, q, qd)
    U = jax.vmap(hj.potential_energy, in_axes=(None, 0))(robot, q)
    return dict(q=q, qd=qd, W=w, T=T, U=U, result=sol.result._value, steps=sol.stats["num_accepted_steps"])


Q0 = jnp.asarray(REFERENCE["q"])
QD0 = jnp.array([0.8, -0.6, 1.2, -1.5])
# gravity along +y: the initial pose (close to +y) hangs near the stable equilibrium, so the motion
# stays moderate and the tolerance 1e-12 needs few steps
G_UP = (0.3, 9.81)

CASES = {
    "free": lambda r: r.replace(k=0.0, d=0.0),
    "gravity": lambda r: with_gravity(r.replace(k=0.0, d=0.0), G_UP),
    "damped": lambda r: with_gravity(r.replace(k=0.5, d=0.2), G_UP),
}


@pytest.fixture(scope="module")
def motions():
    out = {}
    for case, make in CASES.items():
        res = {k: np.asarray(v) for k, v in _solve(make(hj.paper_robot()), Q0, QD0).items()}
        assert int(res["result"]) == 0, f"{case}: diffrax did not reach t1"
        out[case] = res
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_the_robot_really_moves(motions, case):
    m = motions[case]
    assert np.all(np.isfinite(m["q"])) and np.all(np.isfinite(m["qd"]))
    assert np.min(np.ptp(m["q"], axis=0)) > 0.5  # every variable moves substantially


def test_kinetic_energy_conserved_without_forces(motions):
    m = motions["free"]
    T = m["T"]
    assert np.all(m["U"] == 0.0)
    drift = np.max(np.abs(T - T[0])) / T[0]
    assert drift < 1e-8, drift


def test_total_energy_conserved_with_gravity(motions):
    m = motions["gravity"]
    T, U = m["T"], m["U"]
    E = T + U
    drift = np.max(np.abs(E - E[0])) / max(abs(E[0]), T[0])
    assert drift < 1e-8, drift
    assert np.ptp(T) > 0.5 * T[0]  # energy really flows between T and U
    assert np.all(m["W"] == 0.0)


def test_energy_balance_with_damping(motions):
    """E(t) − E(0) = −∫ q̇ᵀ D q̇ dt, E = T + U_g + ½ qᵀ K q."""
    m = motions["damped"]
    E = m["T"] + m["U"]
    W = m["W"]
    assert W[-1] > 0.5 * m["T"][0]  # a real loss, not a rounding effect
    assert np.all(np.diff(E) < 0) and np.all(np.diff(W) > 0)  # E decreases strictly, W increases
    err = np.max(np.abs((E - E[0]) + W)) / W[-1]
    assert err < 1e-8, err
