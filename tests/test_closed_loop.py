"""The closed loop (hyriso_jax.simulation): Lyapunov identities along solves, eq. (4), Theorem 1, the
subtasks in the paper's cluttered scenario and in a joint-limit scenario, disturbances, failure as
data, compilation reuse and float32.

Compilation dominates the cost (~10 s per distinct closed-loop structure), so every structure is
simulated once in a module-scoped fixture and its Trajectory is shared:

* structure A (exact controller, paper circle, joint limits monitored, no subtask) runs through
  ``sim_A``, a jit wrapper with a trace counter: the base run, the matched run (s(0) = 0), the
  failing runs and the no-retrace test all reuse its one compile;
* A + the joint-limit subtask; the adaptive controller (Theorem 1); the paper's lines runs with
  and without the obstacle subtask; the disturbed circle with both force entries; A in float32.
"""

import jax

jax.config.update("jax_enable_x64", True)

from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.controllers import AdaptiveController, ExactController  # noqa: E402
from hyriso_jax.disturbances import StepForce  # noqa: E402
from hyriso_jax.metrics import run_metrics  # noqa: E402
from hyriso_jax.references import Circle, paper_circle  # noqa: E402
from hyriso_jax.runner import RunConfig, execute, with_horizon  # noqa: E402
from hyriso_jax.simulation import STATUS, Scenario, SolverConfig, simulate  # noqa: E402
from hyriso_jax.subtasks import JointLimits  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
ROBOT = hj.paper_robot()
Q0 = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])
W = 0.25 * np.pi

# With the paper's K_s = I the s-dynamics have a time constant of seconds (M₀/K_s), so the exact
# loop uses K_s = 50 (Λ = 18, the paper's adaptive Λ): s and e are down to ~1e-10 by t = 3.5 s, and
# a 6 s horizon leaves 2 s of converged tracking.
KS, LAM, HORIZON = 50.0, 18.0, 6.0
# The joint-limit scenario: bending variable q₃ (0-based index 2) limited to [0, 1.6] rad.  Along
# the base run it reaches ≈ 2.4 rad (q₃(0) = π/5); the other variables are unlimited.
LIMITS = JointLimits([-np.inf, -np.inf, 0.0, -np.inf], [np.inf, np.inf, 1.6, np.inf])
CFG_A = SolverConfig(rtol=1e-9, atol=1e-11, n_save=601, max_steps=20_000)  # base run: ~9000 steps

TRACES = {"A": 0}


def _sim_A(sc):
    TRACES["A"] += 1  # runs only while tracing
    return simulate(sc, CFG_A)


sim_A = eqx.filter_jit(_sim_A)

_metrics = eqx.filter_jit(run_metrics)
_mass = jax.jit(jax.vmap(hj.mass_matrix, in_axes=(None, 0)))
_jac = jax.jit(jax.vmap(hj.tip_jacobian, in_axes=(None, 0)))
_obstacle_points = jax.jit(
    jax.vmap(lambda robot, q: hj.link_points(robot, q, (2, 3, 3), jnp.array([0.0, 0.0, 0.5])), in_axes=(None, 0))
)


def scenario_A(**kw):
    """Structure A: exact controller (K_s = 50, Λ = 18) on the paper circle from the paper's q₀."""
    ctrl = ExactController(ROBOT, lam=kw.pop("lam", LAM), ks=kw.pop("ks", KS))
    sc = Scenario(plant=kw.pop("plant", ROBOT), controller=ctrl, reference=kw.pop("reference", paper_circle()),
                  q0=jnp.asarray(kw.pop("q0", Q0)), qd0=jnp.asarray(kw.pop("qd0", np.zeros(4))),
                  t1=jnp.asarray(kw.pop("t1", HORIZON)), limits=LIMITS)
    assert not kw
    return sc


def np_traj(tr):
    return {k: np.asarray(v) for k, v in vars(tr).items() if v is not None}


def circle_velocity(t):
    return np.stack([1.75 * W * np.cos(W * t), -W * np.sin(W * t)], -1)


def cumulative_simpson(f, h):
    """∫₀^{t_2k} f dt at the even grid points (composite Simpson)."""
    pairs = h / 3 * (f[:-2:2] + 4 * f[1:-1:2] + f[2::2])
    return np.concatenate([[0.0], np.cumsum(pairs)])


# --- shared runs ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def base():
    sc = scenario_A()
    tr = sim_A(sc)
    return sc, tr, np_traj(tr)


@pytest.fixture(scope="module")
def matched(base):
    """s(0) = 0: q̇(0) = v(0, q₀) = J⁺(Ẋ_d(0) − Λe(0)) (built here from J and the base run's e(0)),
    with Λ = 2 so that e decays visibly over the 3 s horizon."""
    J = np.asarray(_jac(ROBOT, jnp.asarray(Q0[None])))[0]
    v0 = J.T @ np.linalg.solve(J @ J.T, circle_velocity(0.0) - 2.0 * base[2]["e"][0])
    sc = scenario_A(lam=2.0, qd0=v0, t1=3.0)
    tr = sim_A(sc)
    return sc, np_traj(tr)


@pytest.fixture(scope="module")
def limited(base):
    sc = eqx.tree_at(lambda s: s.subtasks, base[0], (LIMITS,))
    tr = simulate(sc, CFG_A)
    return sc, tr, np_traj(tr)


CFG_B = SolverConfig(rtol=1e-9, atol=1e-11, n_save=601)


def _theorem1_run(plant):
    ctrl = AdaptiveController(plant)  # the paper's Λ = 18, K_s = I, Γ = 2.75, Θ₀ = 0.05·1
    sc = Scenario(plant, ctrl, paper_circle(), jnp.asarray(Q0), jnp.zeros(4), jnp.asarray(HORIZON))
    return sc, np_traj(simulate(sc, CFG_B))


def _theorem1_V(sc, tr):
    """V = ½(sᵀM₀s + Θ̃ᵀΓ⁻¹Θ̃), M₀ = A⁻¹M, Θ̃ = Θ̂ − Θ₂; and its claimed rate −sᵀ(D₀ + K_s)s."""
    plant, ctrl = sc.plant, sc.controller
    a = np.asarray(hj.actuator_gains(plant))
    M0 = np.asarray(_mass(plant, jnp.asarray(tr["q"]))) / a[None, :, None]
    s = tr["s"]
    tt = tr["controller_state"] - np.asarray(hj.theta(plant))[None]
    Gi = np.linalg.inv(np.asarray(ctrl.gamma))
    V = 0.5 * (np.einsum("ti,tij,tj->t", s, M0, s) + np.einsum("ti,ij,tj->t", tt, Gi, tt))
    D0 = np.diag(np.asarray(hj.damping_matrix(plant))) / a
    rate = -np.einsum("ti,i,ti->t", s, D0 + np.asarray(ctrl.ks), s)
    return V, rate, tt


@pytest.fixture(scope="module")
def theorem1():
    """All actuator gains equal (a₂ = a₁ = 2, so A = 2I): the setting in which the proof holds."""
    return _theorem1_run(ROBOT.replace(a2=2.0))


@pytest.fixture(scope="module")
def lines():
    """The paper's lines runs (adaptive) shortened to 20 s: the unprotected robot first comes within
    r at t ≈ 17.5 s (min distance ≈ 0.027 m between 19 and 20 s, as in the full 45 s run), while with
    the subtask the minimum stays ≈ 0.65 m.  n_save = 801 matches ``reproduce --quick``'s lines grid,
    so these two compiles are shared with the slow reproduce test."""
    out = {}
    for name in ("lines_adaptive", "lines_adaptive_subtask"):
        rc = with_horizon(load_run(CONFIGS / f"{name}.toml"), 20.0, 801)
        out[name] = (rc, execute(rc))
    return out


ONSET = 0.5


@pytest.fixture(scope="module")
def disturbed():
    """circle_adaptive_disturbed with the onset moved to 0.5 s and a 1.5 s horizon (the solver
    config is the file's, so the "physical" compile is shared with tests/test_cli.py)."""
    rc = load_run(CONFIGS / "circle_adaptive_disturbed.toml")
    assert rc.scenario.disturbance.entry == "physical"
    out = {}
    for entry in ("physical", "scaled"):
        force = StepForce(rc.scenario.disturbance.force, ONSET, entry=entry)
        sc = eqx.tree_at(lambda s: s.disturbance, rc.scenario, force)
        out[entry] = execute(with_horizon(RunConfig(rc.name, sc, rc.solver, rc.source), 1.5))
    return out


# --- the exact-parameter loop ------------------------------------------------------------------------------


def test_exact_loop_succeeds(base):
    _, tr, a = base
    assert int(tr.status) == STATUS.index("success") == 0
    assert float(tr.t_end) == HORIZON and bool(np.all(a["valid"]))
    assert np.all(np.isfinite(a["q"])) and np.all(np.isfinite(a["p"]))


def test_exact_loop_lyapunov_identity(base):
    """V = ½ sᵀMs obeys dV/dt = −sᵀ(A K_s + D)s (the exact-parameter loop M ṡ + C s + D s = −A K_s s
    and the skew symmetry of Ṁ − 2C): V(t) − V(0) equals the integral of the right side."""
    sc, _, a = base
    s = a["s"]
    M = np.asarray(_mass(ROBOT, jnp.asarray(a["q"])))
    V = 0.5 * np.einsum("ti,tij,tj->t", s, M, s)
    AKs_D = np.asarray(hj.actuator_gains(ROBOT)) * KS + np.diag(np.asarray(hj.damping_matrix(ROBOT)))
    rhs = -np.einsum("ti,i,ti->t", s, AKs_D, s)
    h = a["t"][1] - a["t"][0]
    # from t = 0.02 s on: the first few ms hold a fast mode (M⁻¹AK_s has time constants ~1 ms)
    # that the 0.01 s save grid cannot resolve for the quadrature
    integral = cumulative_simpson(rhs[2:], h)
    assert V[0] > 1.0  # s(0) = −v(0, q₀) is far from 0
    np.testing.assert_allclose(V[2::2] - V[2], integral, rtol=0, atol=2e-6 * V[0])
    # and V decreases monotonically to ~0
    assert np.all(np.diff(V) <= 1e-12 * V[0])
    assert V[-1] < 1e-15 * V[0]


def test_exact_loop_tracks_circle(base):
    _, _, a = base
    en = np.linalg.norm(a["e"], axis=1)
    assert en[0] > 0.05  # the paper's q₀ starts ~9 cm off the circle
    late = a["t"] >= 4.0
    assert np.max(en[late]) < 1e-6
    # the error is e = h(q) − X_d with X_d the paper circle
    np.testing.assert_allclose(a["xd"][:, 0], -0.75 + 1.75 * np.sin(W * a["t"]), atol=1e-13)
    np.testing.assert_allclose(a["e"], a["x"] - a["xd"], atol=1e-13)


def test_task_error_identity_along_run(base):
    """With the feed-forward v, J v = Ẋ_d − Λe, so ė + Λe = J s at every saved point."""
    _, _, a = base
    J = np.asarray(_jac(ROBOT, jnp.asarray(a["q"])))
    e_dot = np.einsum("tij,tj->ti", J, a["qd"]) - circle_velocity(a["t"])
    lhs = e_dot + LAM * a["e"]
    np.testing.assert_allclose(lhs, np.einsum("tij,tj->ti", J, a["s"]), atol=1e-9)


def test_eq4_holds_once_s_is_zero(matched):
    """Starting on s = 0 with exact parameters, s stays 0, and eq. (4) ė = −Λe holds: e(t) = e(0)e^{−Λt}."""
    sc, a = matched
    assert int(a["status"]) == 0
    assert np.max(np.abs(a["s"])) < 1e-7
    J = np.asarray(_jac(ROBOT, jnp.asarray(a["q"])))
    e_dot = np.einsum("tij,tj->ti", J, a["qd"]) - circle_velocity(a["t"])
    lam_e = 2.0 * a["e"]
    np.testing.assert_allclose(e_dot, -lam_e, rtol=0, atol=1e-6 * np.max(np.abs(lam_e)))
    np.testing.assert_allclose(a["e"], a["e"][0] * np.exp(-2.0 * a["t"])[:, None], rtol=1e-6, atol=1e-12)
    assert np.linalg.norm(a["e"][-1]) < 0.01 * np.linalg.norm(a["e"][0])


# --- Theorem 1 -----------------------------------------------------------------------------------------


def test_theorem1_lyapunov_non_increasing(theorem1):
    sc, a = theorem1
    assert int(a["status"]) == 0
    np.testing.assert_array_equal(np.asarray(hj.actuator_gains(sc.plant)), [2.0, 2.0, 2.0, 2.0])
    V, rate, tt = _theorem1_V(sc, a)
    assert np.all(np.diff(V) <= 1e-7 * V[0])
    assert V[-1] < 0.1 * V[0]
    assert np.all(rate <= 0)
    # V̇ = −sᵀ(D₀ + K_s)s: integrate the rate along the run
    # (Simpson on the 0.01 s grid; a sharp transient of s near t = 0.9 s limits its accuracy to ~1e-4)
    h = a["t"][1] - a["t"][0]
    np.testing.assert_allclose(V[2::2] - V[2], cumulative_simpson(rate[2:], h), rtol=0, atol=3e-4 * V[0])
    # boundedness of Θ̃ (the proof's corollary): Θ̃ᵀΓ⁻¹Θ̃ ≤ 2V(0) with Γ = 2.75 I
    assert np.max(np.sum(tt**2, axis=1)) <= 2.75 * 2 * V[0] * (1 + 1e-9)


def test_theorem1_lyapunov_needs_equal_actuator_gains():
    """With the paper's A = diag(2, 2, 0.1, 0.1), M₀ = A⁻¹M is not symmetric and Ṁ₀ − 2C₀ is not
    skew-symmetric, so the proof's V is not a Lyapunov function of the loop: it grows markedly
    along the paper's own circle run (same compile as the Theorem 1 run)."""
    sc, a = _theorem1_run(ROBOT)
    V, _, _ = _theorem1_V(sc, a)
    assert np.max(np.diff(V)) > 0.1 * V[0]


# --- subtasks in closed loop --------------------------------------------------------------------------------


def _min_distance_from_q(rc, q):
    q = q[np.all(np.isfinite(q), axis=1)]
    pts = np.asarray(_obstacle_points(rc.scenario.plant, jnp.asarray(q)))
    centres = np.asarray(rc.scenario.obstacles.centers)
    return np.min(np.linalg.norm(pts[:, :, None, :] - centres[None, None], axis=-1))


def test_lines_without_subtask_collides(lines):
    rc, res = lines["lines_adaptive"]
    assert rc.scenario.subtasks == ()
    m = res.metrics
    assert m["status"] == 0 and m["collided"] and m["time_inside_r"] > 0
    d = _min_distance_from_q(rc, np.asarray(res.trajectory.q))
    np.testing.assert_allclose(m["min_obstacle_distance"], d, rtol=1e-12)
    assert d < 0.3


def test_lines_with_subtask_stays_clear_of_r(lines):
    rc, res = lines["lines_adaptive_subtask"]
    assert len(rc.scenario.subtasks) == 1
    m = res.metrics
    assert m["status"] == 0 and not m["collided"] and m["time_inside_r"] == 0
    d = _min_distance_from_q(rc, np.asarray(res.trajectory.q))
    np.testing.assert_allclose(m["min_obstacle_distance"], d, rtol=1e-12)
    assert d > 0.3


def test_joint_limit_violated_without_subtask(base):
    sc, tr, a = base
    assert sc.subtasks == () and sc.limits is LIMITS
    m = _metrics(tr, sc)
    over = np.max(a["q"][:, 2]) - 1.6
    assert over > 0.3
    np.testing.assert_allclose(float(m["joint_limit_violation"]), over, rtol=1e-12)


def test_joint_limit_respected_with_subtask(limited):
    sc, tr, a = limited
    assert int(tr.status) == 0
    m = _metrics(tr, sc)
    assert float(m["joint_limit_violation"]) == 0.0
    assert np.all((a["q"][:, 2] > 0.0) & (a["q"][:, 2] < 1.6))
    # the null-space motion leaves the tracking alone
    assert float(m["rms_error_after_transient"]) < 1e-6


# --- disturbance --------------------------------------------------------------------------------------------


def test_disturbance_entry_matters_only_after_onset(disturbed):
    phys, scal = (disturbed[k].trajectory for k in ("physical", "scaled"))
    assert int(phys.status) == 0 and int(scal.status) == 0
    t = np.asarray(phys.t)
    before = t < ONSET
    assert before.sum() > 100
    for k in ("q", "qd", "controller_state", "x", "p"):
        np.testing.assert_array_equal(np.asarray(getattr(phys, k))[before], np.asarray(getattr(scal, k))[before])
    diff = np.abs(np.asarray(phys.x) - np.asarray(scal.x))
    assert np.max(diff[t >= ONSET + 0.5]) > 1e-3


# --- failure as data --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def absurd():
    """K_s = 10⁶: the explicit solver needs tiny steps and exhausts max_steps = 20 000."""
    sc = scenario_A(ks=1e6)
    return sc, sim_A(sc)


@pytest.fixture(scope="module")
def unreachable():
    """A set-point 5 m away (total length 4 m) — a Circle with zero radii, to reuse structure A —
    drives the arm straight, into the singular configuration."""
    sc = scenario_A(reference=Circle(center=(0.0, 5.0), radii=(0.0, 0.0)), lam=1.0)
    return sc, sim_A(sc)


def test_absurd_gains_return_max_steps(absurd):
    sc, tr = absurd
    assert int(tr.status) == STATUS.index("max_steps") == 1
    assert int(tr.n_steps) == CFG_A.max_steps
    assert float(tr.t_end) < HORIZON
    valid = np.asarray(tr.valid)
    assert valid[0] and not valid[-1]
    assert np.all(np.isnan(np.asarray(tr.q)[~valid]))


def test_unreachable_target_stops_at_singularity(unreachable):
    sc, tr = unreachable
    assert int(tr.status) in (STATUS.index("singular_jacobian"), STATUS.index("runaway"))
    assert float(tr.t_end) < HORIZON
    valid = np.asarray(tr.valid)
    assert valid.sum() >= 10  # the run gets somewhere before stopping
    smin = np.asarray(tr.sigma_min)[valid]
    assert smin[-1] < 0.1 * smin[0]  # it was stopped on the way into the singular configuration
    np.testing.assert_allclose(float(tr.t_end), np.asarray(tr.t)[valid][-1])


@pytest.mark.parametrize("which", ["absurd", "unreachable"])
def test_metrics_finite_after_early_stop(which, request):
    """A run stopped early still has well-defined metrics over its valid part (metrics.py: "a run
    stopped by a terminal event counts up to its end")."""
    sc, tr = request.getfixturevalue(which)
    m = _metrics(tr, sc)
    for k in ("final_error", "min_singular_value_J", "t_end", "joint_limit_violation"):
        assert np.isfinite(float(m[k])), k
    # these runs end before the 4 s transient window: the after-transient metrics are undefined (NaN)
    assert float(m["t_end"]) < 4.0
    assert np.isnan(float(m["max_error_after_transient"])) and np.isnan(float(m["rms_error_after_transient"]))
    valid = np.asarray(tr.valid)
    e = np.linalg.norm(np.asarray(tr.e)[valid], axis=1)
    np.testing.assert_allclose(float(m["final_error"]), e[-1])
    for k in ("rms_error", "effort"):
        assert np.isfinite(float(m[k])), f"{k} = {float(m[k])} (trajectory t after the stop: {np.asarray(tr.t)[~valid][:2]})"


# --- compilation reuse ----------------------------------------------------------------------------------------


def test_no_retrace_when_values_change(base):
    sc0 = base[0]
    n0 = TRACES["A"]
    assert n0 >= 1
    variants = [
        scenario_A(ks=20.0, lam=10.0),  # gains
        scenario_A(q0=Q0 + np.array([0.05, -0.05, 0.1, 0.0])),  # initial state
        eqx.tree_at(lambda s: s.plant, sc0, ROBOT.replace(m3=0.7, m4=0.3, k=0.05)),  # plant masses, stiffness
        scenario_A(t1=2.0),  # horizon
    ]
    finals = []
    for sc in variants:
        tr = sim_A(sc)
        assert int(tr.status) == 0
        finals.append(np.asarray(tr.q)[-1])
    assert TRACES["A"] == n0  # no new trace (hence no new compile) for new values
    # and the values did reach the computation
    q_base = base[2]["q"]
    for qf in finals[:3]:
        assert np.max(np.abs(qf - q_base[-1])) > 1e-6


# --- float32 ----------------------------------------------------------------------------------------------------


def test_float32_run_matches_float64(base):
    """Every float leaf of the scenario cast to float32 (x64 stays on: float32 arrays stay float32)."""
    sc64, _, a64 = base
    sc32 = jax.tree.map(lambda x: x.astype(jnp.float32) if eqx.is_inexact_array(x) else x, sc64)
    sc32 = eqx.tree_at(lambda s: s.t1, sc32, jnp.asarray(2.0, jnp.float32))
    tr = simulate(sc32, SolverConfig(n_save=201))  # float32's default tolerances; same 0.01 s grid as the base run
    assert int(tr.status) == 0
    for k in ("t", "q", "qd", "e", "x", "p", "s"):
        assert getattr(tr, k).dtype == jnp.float32, k
    e32 = np.asarray(tr.e, dtype=np.float64)
    np.testing.assert_allclose(np.asarray(tr.t), a64["t"][:201], atol=1e-6)
    np.testing.assert_allclose(e32, a64["e"][:201], rtol=0, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(e32, axis=1), np.linalg.norm(a64["e"][:201], axis=1), rtol=0, atol=1e-4)
