"""Tunable gains and their unconstrained parameterisation.

The tunable gains (any subset of Λ, K_s, Γ, ρ, ε of the controller and the subtask weights) live
in an *unconstrained* pytree ``z`` (a dict of arrays): a gain without an upper bound is
``low + exp(z)`` (positive, scale-free steps), one with bounds ``[low, high]`` is
``low + (high − low)·sigmoid(z)``.  A controller gain is tunable wherever the controller,
built-in or your own, has a floating-point array field of that name: the built-in names
(``TUNABLE``) and any other such field of your own controller (a scalar, a vector tuned per entry
or as one number, or a diagonal matrix tuned on its diagonal).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .simulation import Scenario
from .subtasks import JointLimits, ObstacleAvoidance

TUNABLE = {
    "lam": ("scalar", "diagonal"),
    "ks": ("scalar", "diagonal"),
    "gamma": ("scalar", "diagonal"),
    "rho": ("scalar",),
    "eps": ("scalar",),
    "obstacle_weight": ("scalar",),
    "limit_weight": ("scalar",),
}
_SUBTASK_GAINS = {"obstacle_weight": ObstacleAvoidance, "limit_weight": JointLimits}

class TuneError(ValueError):
    """A tuning setup that cannot work; the message names the field."""


@dataclasses.dataclass(frozen=True)
class GainSpec:
    """One tunable gain: ``name`` in ``TUNABLE``, ``shape`` "scalar" (one number for the whole
    diagonal) or "diagonal", and bounds (``high = inf``: ``low + exp(z)``; else a sigmoid box)."""

    name: str
    shape: str = "scalar"
    low: float = 0.0
    high: float = math.inf

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise TuneError(f"gains: {self.name!r} is not a field name; built-in gains: {list(TUNABLE)}")
        shapes = TUNABLE.get(self.name, ("scalar", "diagonal"))  # another controller field: checked on the scenario
        if self.shape not in shapes:
            raise TuneError(f"gains.{self.name}.shape: unknown {self.shape!r}; allowed: {list(shapes)}")
        if not (math.isfinite(self.low) and self.low >= 0):
            raise TuneError(f"gains.{self.name}.low: must be a finite number >= 0, got {self.low}")
        if not self.high > self.low:
            raise TuneError(f"gains.{self.name}: need low < high, got low = {self.low}, high = {self.high}")

    def natural(self, z):
        """The gain value of the unconstrained ``z``."""
        if math.isinf(self.high):
            return self.low + jnp.exp(z)
        return self.low + (self.high - self.low) * jax.nn.sigmoid(z)

    def unconstrained(self, x) -> np.ndarray:
        """The ``z`` of the gain value ``x`` (inverse of ``natural``); ``x`` must lie inside."""
        x = np.asarray(x, dtype=float)
        if np.any(x <= self.low) or np.any(x >= self.high):
            raise TuneError(f"gains.{self.name}: initial value {x.tolist()} is not inside the bounds "
                            f"({self.low}, {self.high}); widen the bounds or change the controller config")
        if math.isinf(self.high):
            return np.log(x - self.low)
        u = (x - self.low) / (self.high - self.low)
        return np.log(u) - np.log1p(-u)


def _subtask_index(sc: Scenario, cls) -> int | None:
    for k, st in enumerate(sc.subtasks):
        if isinstance(st, cls):
            return k
    return None


def _diag(m):
    return jnp.diagonal(m)


def read_gain(sc: Scenario, name: str):
    """The current value of gain ``name`` in a scenario: a subtask's weight, or the controller's
    field (a square matrix by its diagonal)."""
    if name in _SUBTASK_GAINS:
        return sc.subtasks[_subtask_index(sc, _SUBTASK_GAINS[name])].weight
    v = getattr(sc.controller, name)
    return _diag(v) if v.ndim == 2 else v


def write_gain(sc: Scenario, name: str, value) -> Scenario:
    """A copy of ``sc`` with gain ``name`` set (a scalar broadcasts over a vector or a diagonal)."""
    if name in _SUBTASK_GAINS:
        k = _subtask_index(sc, _SUBTASK_GAINS[name])
        return eqx.tree_at(lambda s: s.subtasks[k].weight, sc, jnp.asarray(value, sc.subtasks[k].weight.dtype))
    old = getattr(sc.controller, name)
    if old.ndim == 2:
        new = jnp.diag(jnp.broadcast_to(value, old.shape[:1]).astype(old.dtype))
    else:
        new = jnp.broadcast_to(value, old.shape).astype(old.dtype)
    return eqx.tree_at(lambda s: getattr(s.controller, name), sc, new)


def _controller_fields(ctrl) -> list[str]:
    """The controller's fields that can be tuned: floating-point arrays of at most two dimensions."""
    return [f.name for f in dataclasses.fields(ctrl)
            if eqx.is_inexact_array(getattr(ctrl, f.name, None)) and getattr(ctrl, f.name).ndim <= 2]


def check_specs(specs: tuple[GainSpec, ...], sc: Scenario) -> None:
    """Refuse gains the scenario does not have (before any compute)."""
    if not specs:
        raise TuneError(f"gains: choose at least one gain to tune; allowed: {list(TUNABLE)}")
    names = [g.name for g in specs]
    if len(set(names)) != len(names):
        raise TuneError(f"gains: a gain is listed twice: {names}")
    ctrl = sc.controller
    fields = _controller_fields(ctrl)
    for g in specs:
        if g.name not in _SUBTASK_GAINS and g.name not in TUNABLE and g.name not in fields:
            raise TuneError(f"gains: unknown gain {g.name!r}; the {type(ctrl).__name__}'s tunable fields: {fields}, "
                            f"subtask weights: {list(_SUBTASK_GAINS)}")
        if g.name not in _SUBTASK_GAINS and g.name not in fields:
            raise TuneError(f"gains.{g.name}: the {type(ctrl).__name__} has no {g.name}")
        if g.name in _SUBTASK_GAINS:
            cls = _SUBTASK_GAINS[g.name]
            if _subtask_index(sc, cls) is None:
                sec = "obstacles" if cls is ObstacleAvoidance else "joint_limits"
                raise TuneError(f"gains.{g.name}: the scenario has no such subtask (set [{sec}] subtask = true)")
        else:
            m = np.asarray(getattr(ctrl, g.name))
            if m.ndim == 2 and (m.shape[0] != m.shape[1] or np.any(m != np.diag(np.diagonal(m)))):
                raise TuneError(f"gains.{g.name}: only a diagonal {g.name} can be tuned; the controller's is not diagonal")
            if g.shape == "diagonal" and m.ndim == 0:
                raise TuneError(f"gains.{g.name}.shape: the {type(ctrl).__name__}'s {g.name} is a scalar; use shape = 'scalar'")
        v = np.asarray(read_gain(sc, g.name))
        if g.shape == "scalar" and v.ndim == 1 and np.ptp(v) > 0:
            raise TuneError(f"gains.{g.name}.shape: 'scalar' needs equal diagonal entries, the controller has "
                            f"{v.tolist()}; use shape = 'diagonal'")
        g.unconstrained(v)


def initial_z(specs: tuple[GainSpec, ...], sc: Scenario) -> dict[str, Array]:
    """The unconstrained parameters of the scenario's current gains."""
    check_specs(specs, sc)
    z = {}
    for g in specs:
        v = np.asarray(read_gain(sc, g.name))
        if g.shape == "scalar":
            v = v.reshape(-1)[0]
        z[g.name] = jnp.asarray(g.unconstrained(v), sc.q0.dtype)
    return z


def gain_values(z: Mapping[str, Array], specs: tuple[GainSpec, ...]) -> dict[str, Array]:
    """The natural gain values of ``z``."""
    return {g.name: g.natural(z[g.name]) for g in specs}


def apply_gains(sc: Scenario, z: Mapping[str, Array], specs: tuple[GainSpec, ...]) -> Scenario:
    """``sc`` with every tuned gain set from ``z``."""
    for g in specs:
        sc = write_gain(sc, g.name, g.natural(z[g.name]))
    return sc


