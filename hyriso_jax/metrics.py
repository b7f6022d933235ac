"""Per-run metrics from a :class:`~hyriso_jax.simulation.Trajectory` (pure JAX, vmappable).

Time integrals use the trapezoidal rule on the uniform save grid, over the valid part of the
run (a run stopped by a terminal event counts up to its end).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array

from .simulation import STATUS, Scenario, Trajectory

SCALAR_METRICS = (
    "rms_error",
    "rms_error_after_transient",
    "max_error_after_transient",
    "final_error",
    "min_obstacle_distance",
    "collided",
    "time_inside_r",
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
                near_singular: float = 1e-3) -> dict[str, Array]:
    """The metrics of one run (see ``SCALAR_METRICS``; also ``peak_abs_p`` per actuator,
    ``min_distance_per_pair`` (points × obstacles) and ``final_controller_state`` for a
    controller with a state, e.g. Θ̂ of the adaptive law).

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


def _first_near_singular(traj: Trajectory, threshold: float):
    below = traj.valid & (traj.sigma_min < threshold)
    stopped = traj.status == STATUS.index("singular_jacobian")
    return jnp.where(jnp.any(below), traj.t[jnp.argmax(below)], jnp.where(stopped, traj.t_end, jnp.inf))


def status_name(code: int) -> str:
    """The name of a status code (``STATUS``)."""
    return STATUS[int(code)] if 0 <= int(code) < len(STATUS) else f"unknown({int(code)})"
