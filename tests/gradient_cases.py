"""The shared cases of the gradient tests (test_gradients.py, test_gradients_subtask.py): short,
tight-tolerance tuning problems built from the paper's runs."""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from hyriso_jax import objective as O
from hyriso_jax.config import load_run, packaged_config, solver_config
from hyriso_jax.gains import GainSpec, initial_z
from hyriso_jax.runner import with_horizon
from hyriso_jax.uncertainty import make_uncertainty


def near_obstacle(sc, gap=0.5):
    """The scenario with its first obstacle moved to ``gap`` (between r and R) beside the first
    avoidance point's start, so that the subtask acts from t = 0 (the paper's line task meets
    its obstacles only after many seconds)."""
    ob = sc.obstacles
    p0 = np.asarray(ob.points(sc.plant, sc.q0))[0]
    assert float(ob.r[0]) < gap < float(ob.R[0])
    centers = jnp.asarray(ob.centers).at[0].set(jnp.asarray(p0 + np.array([gap, 0.0])))
    k = next(i for i, st in enumerate(sc.subtasks) if type(st) is type(ob))
    sc = eqx.tree_at(lambda s: s.subtasks[k].centers, sc, centers)
    return eqx.tree_at(lambda s: s.obstacles.centers, sc, centers)


def problem(run_name, horizon, specs, gradient, solver=None, **objective):
    rc = with_horizon(load_run(packaged_config(f"paper/{run_name}.toml")), horizon)
    if rc.scenario.obstacles is not None:
        rc = dataclasses.replace(rc, scenario=near_obstacle(rc.scenario))
    sol = dataclasses.replace(rc.solver, rtol=1e-10, atol=1e-12, max_steps=100_000,
                              solver=None if solver is None else solver_config(solver, rtol=1e-10, atol=1e-12).solver)
    model = make_uncertainty(rc.scenario.plant, default={"dist": "uniform_rel", "rel": 0.2})
    return O.make_problem(rc.scenario, model, O.make_objective(**objective), specs, 3, sol, gradient)


ADAPTIVE_SPECS = (GainSpec("lam", low=1.0, high=60.0), GainSpec("gamma", low=0.1, high=20.0),
                  GainSpec("obstacle_weight", low=0.01, high=100.0))
ROBUST_SPECS = (GainSpec("lam", low=1.0, high=60.0), GainSpec("rho", low=0.5, high=40.0),
                GainSpec("eps", low=0.02, high=2.0))
CASES = {
    # the line task with the obstacle subtask on (its weight tuned), an obstacle moved near
    "adaptive": dict(run_name="lines_adaptive_subtask", horizon=0.5, specs=ADAPTIVE_SPECS,
                     objective=dict(w_effort=1e-5, w_collision=10.0, margin=0.3)),
    # the robust circle's transient on Tsit5 in both modes (reverse mode swaps the library's Tsit5
    # for diffrax's: the same method, so the same steps); ESDIRK5 is checked against central
    # differences below
    "robust": dict(run_name="circle_robust", horizon=0.4, specs=ROBUST_SPECS, solver="tsit5",
                   objective=dict(w_effort=1e-5, w_boundary=1e-4)),
}
IDX = np.arange(2)


def grad(case, gradient, solver="same"):
    c = CASES[case]
    p = problem(c["run_name"], c["horizon"], c["specs"], gradient,
                 c.get("solver") if solver == "same" else solver, **c["objective"])
    z = initial_z(p.specs, p.nominal)
    (loss, (mean, per)), g = O.loss_and_grad(z, p, IDX, n_devices=1)
    assert np.all(np.asarray(per["status"]) == 0)
    return p, z, float(loss), {k: np.asarray(v) for k, v in g.items()}


def central(p, z, name, h=1e-5):
    def at(d):
        return float(O.batch_loss(dict(z, **{name: z[name] + d}), p, IDX, n_devices=1)[0])

    return (at(h) - at(-h)) / (2 * h)


