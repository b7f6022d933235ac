"""Uncertainty models: a distribution for every numeric robot parameter, plus optional
perturbations of q(0), of a step disturbance and of the obstacle positions.

Sample i is a pure function of ``(seed, i)`` (``jax.random.fold_in``), so a sweep's results do
not depend on how it is chunked or on how many devices run it.  Only the *plant* is sampled:
the controller keeps its nominal knowledge (Θ₀).
"""

from __future__ import annotations

from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .disturbances import StepForce
from .robot import Robot
from .subtasks import ObstacleAvoidance

DISTRIBUTIONS = {
    "fixed": (),
    "uniform_rel": ("rel",),  # nominal · (1 + U(−rel, rel))
    "lognormal": ("sigma",),  # nominal · exp(σ N(0, 1))  (median = nominal)
    "uniform": ("low", "high"),  # U(low, high)
}
_CODES = {k: i for i, k in enumerate(DISTRIBUTIONS)}


class UncertaintyError(ValueError):
    """A malformed uncertainty model; the message names the field."""


class UncertaintyModel(eqx.Module):
    """Per-parameter distributions over ``robot.parameter_names()`` and state/environment
    perturbations (half-widths of uniform perturbations; zero = none).

    Attributes:
        names: parameter names (static), in ``Robot.parameter_names()`` order.
        codes: distribution kind of each (static).
        a, b: the distribution parameters (rel / σ / low, and high).
        q0_halfwidth: ``(α,)`` uniform perturbation of q(0) [rad].
        force_rel: relative uniform perturbation of the step-force magnitude.
        force_angle: uniform perturbation of its direction [rad] (of a spatial force: about the z axis).
        onset_halfwidth: uniform perturbation of its onset time [s].
        obstacle_halfwidth: uniform perturbation of each obstacle coordinate [m].
    """

    names: tuple[str, ...] = eqx.field(static=True)
    codes: tuple[int, ...] = eqx.field(static=True)
    a: Float[Array, " k"]
    b: Float[Array, " k"]
    q0_halfwidth: Float[Array, " n"]
    force_rel: Float[Array, ""]
    force_angle: Float[Array, ""]
    onset_halfwidth: Float[Array, ""]
    obstacle_halfwidth: Float[Array, ""]

    def sample_robot(self, key, robot: Robot) -> Robot:
        """A plant with every parameter drawn from its distribution (nominal = ``robot``)."""
        s = robot.structure
        nominal = jnp.concatenate([robot.lengths, robot.values, robot.gains])
        ku, kn = jax.random.split(key)
        u = jax.random.uniform(ku, nominal.shape, nominal.dtype)
        z = jax.random.normal(kn, nominal.shape, nominal.dtype)
        codes = np.asarray(self.codes)
        out = nominal
        out = jnp.where(codes == _CODES["uniform_rel"], nominal * (1.0 + self.a * (2.0 * u - 1.0)), out)
        out = jnp.where(codes == _CODES["lognormal"], nominal * jnp.exp(self.a * z), out)
        out = jnp.where(codes == _CODES["uniform"], self.a + (self.b - self.a) * u, out)
        nl, nv = s.n_links, len(s.param_names)
        return eqx.tree_at(lambda r: (r.lengths, r.values, r.gains), robot, (out[:nl], out[nl:nl + nv], out[nl + nv:]))

    def sample_scenario(self, key, scenario):
        """Sample ``scenario``'s plant, initial state, step disturbance and obstacles."""
        kp, kq, kd, ko = jax.random.split(key, 4)
        sc = eqx.tree_at(lambda s: s.plant, scenario, self.sample_robot(kp, scenario.plant))
        dq = self.q0_halfwidth * jax.random.uniform(kq, sc.q0.shape, sc.q0.dtype, -1.0, 1.0)
        sc = eqx.tree_at(lambda s: s.q0, sc, sc.q0 + dq)
        if isinstance(sc.disturbance, StepForce):
            u = jax.random.uniform(kd, (3,), sc.q0.dtype, -1.0, 1.0)
            ang = self.force_angle * u[1]
            c, s_ = jnp.cos(ang), jnp.sin(ang)
            f = sc.disturbance.force * (1.0 + self.force_rel * u[0])
            f = jnp.concatenate([jnp.stack([c * f[0] - s_ * f[1], s_ * f[0] + c * f[1]]), f[2:]])  # 3D: about z
            sc = eqx.tree_at(lambda s: (s.disturbance.force, s.disturbance.onset), sc,
                             (f, sc.disturbance.onset + self.onset_halfwidth * u[2]))
        # shift every obstacle set in the scenario (the monitored one and the subtask alike)
        is_obs = lambda x: isinstance(x, ObstacleAvoidance)  # noqa: E731

        def shift(x):
            if not is_obs(x):
                return x
            d = self.obstacle_halfwidth * jax.random.uniform(ko, x.centers.shape, x.centers.dtype, -1.0, 1.0)
            return eqx.tree_at(lambda o: o.centers, x, x.centers + d)

        return jax.tree.map(shift, sc, is_leaf=is_obs)


def sample_key(seed: int, index) -> Array:
    """The key of sample ``index`` of a sweep with ``seed``: a pure function of both."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), index)


def make_uncertainty(
    robot: Robot,
    params: Mapping[str, Mapping] | None = None,
    default: Mapping | None = None,
    q0_halfwidth=0.0,
    force_rel=0.0,
    force_angle=0.0,
    onset_halfwidth=0.0,
    obstacle_halfwidth=0.0,
) -> UncertaintyModel:
    """Build and validate an uncertainty model for ``robot``.

    ``params`` maps a parameter name (``robot.parameter_names()``) to ``{"dist": kind, ...}``
    with the fields of ``DISTRIBUTIONS[kind]``; ``default`` applies to every *physical*
    parameter and actuator gain not named (lengths stay fixed unless named).
    """
    params = dict(params or {})
    names = robot.parameter_names()
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise UncertaintyError(f"params: unknown parameter(s) {unknown}; allowed: {list(names)}")
    n_len = robot.structure.n_links
    codes, a, b = [], [], []
    for k, name in enumerate(names):
        spec = params.get(name, default if (default is not None and k >= n_len) else {"dist": "fixed"})
        c, x, y = _check_dist(f"params.{name}" if name in params else "default", spec)
        codes.append(c)
        a.append(x)
        b.append(y)
    q0h = np.broadcast_to(np.asarray(q0_halfwidth, dtype=float), (robot.n_vars,))
    for field, val in (("q0.halfwidth", q0h), ("disturbance.magnitude_rel", force_rel), ("disturbance.angle", force_angle),
                       ("disturbance.onset", onset_halfwidth), ("obstacles.halfwidth", obstacle_halfwidth)):
        arr = np.asarray(val, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise UncertaintyError(f"{field}: must be finite, got {arr.tolist()}")
        if np.any(arr < 0):
            raise UncertaintyError(f"{field}: must be >= 0, got {arr.tolist()}")
    f = lambda x: jnp.asarray(np.asarray(x, dtype=float))  # noqa: E731
    return UncertaintyModel(tuple(names), tuple(codes), f(a), f(b), f(q0h), f(force_rel), f(force_angle),
                            f(onset_halfwidth), f(obstacle_halfwidth))


def _check_dist(where: str, spec) -> tuple[int, float, float]:
    if not isinstance(spec, Mapping) or "dist" not in spec:
        raise UncertaintyError(f"{where}: expected a table with dist = one of {list(DISTRIBUTIONS)}")
    kind = spec["dist"]
    if kind not in DISTRIBUTIONS:
        raise UncertaintyError(f"{where}.dist: unknown distribution {kind!r}; allowed: {list(DISTRIBUTIONS)}")
    fields = DISTRIBUTIONS[kind]
    extra = sorted(set(spec) - set(fields) - {"dist"})
    if extra:
        raise UncertaintyError(f"{where}: unknown key(s) {extra} for dist = {kind!r}; allowed: {list(fields)}")
    vals = []
    for fld in fields:
        if fld not in spec:
            raise UncertaintyError(f"{where}.{fld}: missing (dist = {kind!r} needs {list(fields)})")
        v = spec[fld]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise UncertaintyError(f"{where}.{fld}: expected a finite number, got {v!r}")
        vals.append(float(v))
    if kind == "uniform_rel" and not 0.0 <= vals[0] < 1.0:
        raise UncertaintyError(f"{where}.rel: must be in [0, 1) (a relative half-width), got {vals[0]}")
    if kind == "lognormal" and vals[0] < 0:
        raise UncertaintyError(f"{where}.sigma: must be >= 0, got {vals[0]}")
    if kind == "uniform":
        if vals[1] < vals[0]:
            raise UncertaintyError(f"{where}: bounds reversed (low = {vals[0]} > high = {vals[1]})")
        if vals[0] < 0:
            raise UncertaintyError(f"{where}.low: physical parameters are >= 0, got {vals[0]}")
    vals += [0.0] * (2 - len(vals))
    return _CODES[kind], vals[0], vals[1]
