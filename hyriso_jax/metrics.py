"""Per-run metrics from a :class:`~hyriso_jax.simulation.Trajectory` (pure JAX, vmappable).

Time integrals use the trapezoidal rule on the uniform save grid, over the valid part of the
run (a run stopped by a terminal event counts up to its end).

Obstacle clearance comes in two forms.  The *three-point* metrics (``min_obstacle_distance``,
``collided``, ``time_inside_r``) use the distances of the avoidance subtask's points (the
configured ``obstacles.points``) to the obstacle centres, as saved in the trajectory.  The
*whole-body* metrics (``min_body_distance``, ``min_body_clearance``, ``body_collided``) use the
distance from each obstacle centre to every link's whole centreline (rigid segments and
constant-curvature soft arcs, exact: :func:`~hyriso_jax.kinematics.link_distances` for planar robots,
:func:`~hyriso_jax.spatial_kinematics.link_distances` for spatial ones), recomputed
from the saved q on the plant's own lengths at every valid save point.  Since the points lie on
the links, ``min_body_distance ≤ min_obstacle_distance`` always, and ``collided`` implies
``body_collided``.  Between save points neither form looks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array

from .plant import loop_model
from .simulation import STATUS, Scenario, Trajectory

SCALAR_METRICS = (
    "rms_error",
    "rms_error_after_transient",
    "max_error_after_transient",
    "final_error",
    "min_obstacle_distance",
    "collided",
    "time_inside_r",
    "min_body_distance",
    "min_body_clearance",
    "body_collided",
    "effort",
    "min_singular_value_J",
    "joint_limit_violation",
    "t_end",
    "n_steps",
    "status",
)


def trapezoid(y, t, w):
    """∫ y dt over the points where w (0/1) holds."""
    yw = jnp.where(w > 0, y, 0.0)
    both = (w[1:] * w[:-1]) > 0
    seg = jnp.where(both, 0.5 * (yw[1:] + yw[:-1]) * jnp.diff(t), 0.0)
    return jnp.sum(seg)


def run_metrics(traj: Trajectory, scenario: Scenario, transient: float = 4.0,
                near_singular: float = 1e-3, whole_body: bool = True) -> dict[str, Array]:
    """The metrics of one run (see ``SCALAR_METRICS``; also ``peak_abs_p`` per actuator,
    ``min_distance_per_pair`` (points × obstacles), ``min_body_distance_per_link`` (links ×
    obstacles) and ``final_controller_state`` for a controller with a state, e.g. Θ̂ of the
    adaptive law).

    Obstacles (over the valid save points; inf / False / 0 without obstacles):

    - ``min_obstacle_distance``: min over time, avoidance points j and obstacles k of d_jk, the
      point-to-centre distance; ``collided``: some d_jk < r_k; ``time_inside_r``: the time
      during which some d_jk < r_k.
    - ``min_body_distance``: min over time, links i and obstacles k of D_ik, the distance from
      obstacle k's centre to the whole of link i (segment or arc); ``min_body_clearance``: min
      of D_ik − r_k (negative: some part of the robot came inside an obstacle's r);
      ``body_collided``: ``min_body_clearance < 0``, i.e. some D_ik < r_k — "some point of the
      robot comes within r".  The links are lines (no thickness).  ``whole_body=False``
      leaves these out (see :func:`body_metrics`).

    ``rms_error`` is sqrt of the time mean of ‖e‖² over the whole run; the ``_after_transient``
    ones start at ``transient`` seconds.  ``t_near_singular`` is the first saved time at which
    σ_min(J) < ``near_singular`` (the end of the run if a singular-Jacobian stop came between
    two save points; inf if neither happened).
    """
    t = traj.t
    w = traj.valid.astype(t.dtype)
    en2 = jnp.sum(jnp.where(traj.valid[:, None], traj.e, 0.0) ** 2, -1)
    en = jnp.sqrt(en2)
    tiny = max(1e-300, float(jnp.finfo(t.dtype).tiny))  # 1e-300 would be 0 in float32
    duration = jnp.maximum(trapezoid(jnp.ones_like(t), t, w), tiny)
    late = w * (t >= transient)
    late_duration = jnp.maximum(trapezoid(jnp.ones_like(t), t, late), tiny)
    last = jnp.argmax(jnp.where(traj.valid, t, -jnp.inf))
    out = {
        "rms_error": jnp.sqrt(trapezoid(en2, t, w) / duration),
        # undefined (NaN) for a run that ends before the transient window does
        "rms_error_after_transient": jnp.where(jnp.any(late > 0), jnp.sqrt(trapezoid(en2, t, late) / late_duration), jnp.nan),
        "max_error_after_transient": jnp.where(jnp.any(late > 0), jnp.max(jnp.where(late > 0, en, 0.0)), jnp.nan),
        "final_error": en[last],
        "effort": trapezoid(jnp.sum(jnp.where(traj.valid[:, None], traj.p, 0.0) ** 2, -1), t, w),
        "peak_abs_p": jnp.max(jnp.where(traj.valid[:, None], jnp.abs(traj.p), 0.0), axis=0),
        "min_singular_value_J": jnp.min(jnp.where(traj.valid, traj.sigma_min, jnp.inf)),
        "t_near_singular": _first_near_singular(traj, near_singular),
        "t_end": traj.t_end,
        "n_steps": traj.n_steps,
        "status": traj.status,
    }
    if traj.obstacle_distance is not None and scenario.obstacles is not None:
        d = jnp.where(traj.valid[:, None, None], traj.obstacle_distance, jnp.inf)
        per_pair = jnp.min(d, axis=0)
        inside = jnp.any(d < scenario.obstacles.r[None, None, :], axis=(1, 2)).astype(t.dtype)
        out["min_obstacle_distance"] = jnp.min(per_pair)
        out["min_distance_per_pair"] = per_pair
        out["collided"] = jnp.any(per_pair < scenario.obstacles.r[None, :])
        out["time_inside_r"] = trapezoid(inside, t, w)
    else:
        out["min_obstacle_distance"] = jnp.asarray(jnp.inf, t.dtype)
        out["collided"] = jnp.asarray(False)
        out["time_inside_r"] = jnp.zeros((), t.dtype)
    if whole_body:
        out.update(body_metrics(traj, scenario))
    if scenario.limits is not None:
        lim = scenario.limits
        act = jnp.asarray(lim.active)
        over = jnp.maximum(jnp.maximum(traj.q - lim.q_max, lim.q_min - traj.q), 0.0)
        over = jnp.where(traj.valid[:, None] & act[None, :], over, 0.0)
        out["joint_limit_violation"] = jnp.max(over)
    else:
        out["joint_limit_violation"] = jnp.zeros((), t.dtype)
    if traj.controller_state is not None:
        out["final_controller_state"] = jax.tree.map(lambda x: x[last], traj.controller_state)
    return out


def body_metrics(traj: Trajectory, scenario: Scenario) -> dict[str, Array]:
    """The whole-body clearance metrics of :func:`run_metrics` alone: ``min_body_distance``,
    ``min_body_distance_per_link`` (links × obstacles), ``min_body_clearance`` and
    ``body_collided``, from the saved q of the valid save points and the plant's lengths
    (the robot type's ``link_distances`` through :func:`~hyriso_jax.plant.loop_model`, exact;
    T × links × obstacles distances).

    XLA:CPU generates the code of a compiled program as a whole, so adding operations to the
    program of a solve can change the last bits of an implicit solver's steps.
    :func:`hyriso_jax.runner.execute` therefore computes these in a program of their own, after
    the solve (``run_metrics(..., whole_body=False)`` in the solve's program): a run's other
    metrics are those of the same solve without them, bit for bit."""
    dt = traj.t.dtype
    if scenario.obstacles is None:
        inf = jnp.asarray(jnp.inf, dt)
        return {"min_body_distance": inf, "min_body_clearance": inf, "body_collided": jnp.asarray(False)}
    ob = scenario.obstacles
    model = loop_model(scenario.plant)
    d = jax.vmap(lambda q: model.link_distances(scenario.plant, q, ob.centers))(traj.q)  # (T, links, obstacles)
    per_link = jnp.min(jnp.where(traj.valid[:, None, None], d, jnp.inf), axis=0)
    clearance = jnp.min(per_link - ob.r[None, :])
    return {"min_body_distance": jnp.min(per_link), "min_body_distance_per_link": per_link,
            "min_body_clearance": clearance, "body_collided": clearance < 0}


def _first_near_singular(traj: Trajectory, threshold: float):
    below = traj.valid & (traj.sigma_min < threshold)
    stopped = traj.status == STATUS.index("singular_jacobian")
    return jnp.where(jnp.any(below), traj.t[jnp.argmax(below)], jnp.where(stopped, traj.t_end, jnp.inf))


def status_name(code: int) -> str:
    """The name of a status code (``STATUS``)."""
    return STATUS[int(code)] if 0 <= int(code) < len(STATUS) else f"unknown({int(code)})"
