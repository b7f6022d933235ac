"""Robot description: a serial chain of rigid and constant-curvature soft links.

A :class:`Robot` is an ``equinox.Module`` whose array leaves are the numeric parameters
(lengths, physical parameters, actuator gains, gravity) and whose static part is a hashable
:class:`RobotStructure` (link kinds, joint types, actuator groups, which physical parameter each
body uses).  One compile therefore serves every parameter value, and a batch of robots is the
same pytree with a leading axis on its leaves.

Conventions (the documentation's *Modelling conventions*, ``docs/conventions.md``): links are numbered from the base; each link
has a revolute (one configuration variable) or fixed base joint; a soft link adds its bending
angle θ; within a soft link with a revolute joint the joint angle comes first.

Physical parameters are named entries of ``Robot.values``: link masses ``m1..mn``, rigid
inertias ``I1..``, motor masses ``mm2..`` (motor at the base joint of link i; the base motor of
link 1 does not move and is ignored), the end-effector mass ``m*``, soft damping ``d3..`` and
stiffness ``k3..``.  A value given as a name of a *shared* parameter (e.g. the paper's common
``k`` and ``d``) makes several links use one entry.  Actuator gains are named by their group.
"""

import abc
import dataclasses
import functools
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from equinox import AbstractVar
from jaxtyping import Array, Float

from . import builtin_robots as _designs

LINK_KINDS = ("rigid", "soft")
JOINT_TYPES = ("revolute", "fixed")
MASS_MODELS = ("chord_point", "arc")  # how a soft link's mass is distributed (LinkSpec.mass_model)

Number = float | int
ParamValue = Number | str  # a number, or the name of a shared parameter


class RobotError(ValueError):
    """A robot description is malformed; the message names the field and what is allowed."""


@dataclasses.dataclass(frozen=True)
class LinkSpec:
    """User-facing description of one link (numbers or names of shared parameters).

    ``joint_group`` is the actuator group of the base joint (revolute joints only);
    ``bending_group`` the group of the bending variable (soft links only).
    ``motor_mass`` is the motor at this link's base joint (revolute only; ignored on link 1).
    ``mass_model`` (soft links only, one of ``MASS_MODELS``): ``"chord_point"`` (the default,
    the paper's: the mass is a point at the chord centre) or ``"arc"`` (uniform line density along
    the arc, with its exact kinetic energy; :mod:`hyriso_jax.arc`).
    """

    kind: str
    joint: str
    length: Number
    mass: ParamValue
    inertia: ParamValue | None = None
    stiffness: ParamValue | None = None
    damping: ParamValue | None = None
    motor_mass: ParamValue | None = None
    joint_group: str | None = None
    bending_group: str | None = None
    mass_model: str | None = None


class ChainStructure:
    """What every robot structure derives from its fields ``kinds``, ``var_group``,
    ``group_names``, ``param_names`` and ``theta_layout``: the sizes and Θ₂'s names (shared by
    :class:`RobotStructure` and :class:`~hyriso_jax.spatial_robot.SpatialStructure`)."""

    @property
    def n_links(self) -> int:
        return len(self.kinds)

    @property
    def n_vars(self) -> int:
        """α, the number of configuration variables."""
        return len(self.var_group)

    @property
    def n_groups(self) -> int:
        return len(self.group_names)

    @property
    def n_theta(self) -> int:
        """β, the length of Θ₂."""
        return len(self.theta_layout)

    @functools.cached_property
    def theta_names(self) -> tuple[str, ...]:
        """``"φ/a_g"`` for every entry of Θ₂, in the order of ``theta_layout``."""
        return tuple(f"{self.param_names[k]}/{self.group_names[g]}" for k, g in self.theta_layout)


@dataclasses.dataclass(frozen=True, repr=False)
class RobotStructure(ChainStructure):
    """The static (hashable) part of a robot: what decides shapes and traced code.

    Index tuples hold ``-1`` where an entry does not exist.  ``arc_mass`` marks the soft links
    whose mass is spread uniformly along the arc (``mass_model = "arc"``; empty or all False:
    every soft link's mass is a point at its chord centre).
    """

    name: str
    kinds: tuple[str, ...]
    joints: tuple[str, ...]
    joint_var: tuple[int, ...]  # per link: q index of the revolute joint angle, or -1
    bend_var: tuple[int, ...]  # per link: q index of the bending angle θ, or -1
    var_group: tuple[int, ...]  # per q variable: actuator group index
    group_names: tuple[str, ...]
    param_names: tuple[str, ...]  # names of the entries of Robot.values
    mass_idx: tuple[int, ...]  # per link
    inertia_idx: tuple[int, ...]  # per link (-1 for soft links)
    motor_idx: tuple[int, ...]  # per link (-1: no motor body)
    damping_idx: tuple[int, ...]  # per link (-1 for rigid links)
    stiffness_idx: tuple[int, ...]  # per link (-1 for rigid links)
    ee_idx: int  # -1: no end-effector mass
    arc_mass: tuple[bool, ...] = ()  # per link: soft link with its mass along the arc

    def __repr__(self) -> str:
        # the dataclass repr, with ``arc_mass`` only when some link has arc mass: the repr of a
        # robot without one is what it was before the field existed (sweep fingerprints hash it)
        fields = [f.name for f in dataclasses.fields(self) if f.name != "arc_mass" or any(self.arc_mass)]
        return f"{type(self).__qualname__}(" + ", ".join(f"{k}={getattr(self, k)!r}" for k in fields) + ")"

    # ---- derived static data -------------------------------------------------------------
    @functools.cached_property
    def arc_links(self) -> tuple[int, ...]:
        """The soft links with arc mass, in chain order (their centroids' offsets from the chord
        centres are the columns ``n_links + k`` of :attr:`body_weights`, k the position here)."""
        return tuple(i for i, arc in enumerate(self.arc_mass) if arc)

    @functools.cached_property
    def point_bodies(self) -> tuple[tuple[str, int, int], ...]:
        """Point masses as ``(kind, link, param index)``, kind in {"motor", "link", "arc", "ee"}.

        "motor": the base point of ``link``; "link": the rigid centroid or soft chord centre;
        "arc": the centroid of a soft link with arc mass (which also has the relative kinetic
        energy of :mod:`hyriso_jax.arc`); "ee": the tip of the last link.
        """
        out = []
        arc = set(self.arc_links)
        for i in range(self.n_links):
            if self.motor_idx[i] >= 0:
                out.append(("motor", i, self.motor_idx[i]))
            out.append(("arc" if i in arc else "link", i, self.mass_idx[i]))
        if self.ee_idx >= 0:
            out.append(("ee", self.n_links - 1, self.ee_idx))
        return tuple(out)

    @functools.cached_property
    def rotation_bodies(self) -> tuple[tuple[int, int], ...]:
        """Rigid rotational inertias as ``(link, param index)``."""
        return tuple((i, self.inertia_idx[i]) for i in range(self.n_links) if self.inertia_idx[i] >= 0)

    def vars_before(self, link: int) -> tuple[int, ...]:
        """q indices that move the base point of ``link``."""
        out = []
        for i in range(link):
            for v in (self.joint_var[i], self.bend_var[i]):
                if v >= 0:
                    out.append(v)
        return tuple(out)

    def vars_of(self, kind: str, link: int) -> tuple[int, ...]:
        """q indices on which a body's position (or angle) depends (structurally non-zero)."""
        before = self.vars_before(link)
        if kind == "motor":
            return before
        own = tuple(v for v in (self.joint_var[link], self.bend_var[link]) if v >= 0)
        if kind == "rotation":  # absolute orientation of a rigid link
            return before + own
        return before + own  # "link", "arc" and "ee": centroid/chord centre/tip

    @functools.cached_property
    def theta_layout(self) -> tuple[tuple[int, int], ...]:
        """Θ₂ entries as ``(param index, group index)``: φ / a_g for every group g whose rows φ
        reaches, in the order of ``param_names`` then of the groups; structural zeros left out."""
        reach: dict[int, set[int]] = {k: set() for k in range(len(self.param_names))}
        for kind, link, k in self.point_bodies:
            reach[k].update(self.vars_of(kind, link))
        for link, k in self.rotation_bodies:
            reach[k].update(self.vars_of("rotation", link))
        for i in range(self.n_links):
            for k in (self.damping_idx[i], self.stiffness_idx[i]):
                if k >= 0:
                    reach[k].add(self.bend_var[i])
        out = []
        for k in range(len(self.param_names)):
            groups = sorted({self.var_group[j] for j in reach[k]})
            out.extend((k, g) for g in groups)
        return tuple(out)

    @functools.cached_property
    def soft_vars(self) -> tuple[int, ...]:
        return tuple(v for v in self.bend_var if v >= 0)

    @functools.cached_property
    def chain_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Static linear maps of the chain: ``(Bphi, Bth, soft)``.

        ``Bphi @ q`` is every link's base orientation after its joint, ``Bth @ q`` every link's
        bending angle (0 for rigid links), ``soft`` the 0/1 mask of soft links.
        """
        n, a = self.n_links, self.n_vars
        Bphi, Bth = np.zeros((n, a)), np.zeros((n, a))
        acc = np.zeros(a)
        for i in range(n):
            if self.joint_var[i] >= 0:
                acc[self.joint_var[i]] = 1.0
            Bphi[i] = acc
            if self.bend_var[i] >= 0:
                Bth[i, self.bend_var[i]] = 1.0
                acc = acc.copy()
                acc[self.bend_var[i]] = 1.0
            else:
                acc = acc.copy()
        soft = np.array([k == "soft" for k in self.kinds], dtype=float)
        return Bphi, Bth, soft

    @functools.cached_property
    def body_weights(self) -> np.ndarray:
        """``W`` with ``body_points = W @ columns``: the chord vectors of the links, then the
        arc-mass links' (:attr:`arc_links`) centroid offsets from their chord centres."""
        W = np.zeros((len(self.point_bodies), self.n_links + len(self.arc_links)))
        for b, (kind, i, _) in enumerate(self.point_bodies):
            W[b, :i] = 1.0  # base point of link i
            if kind == "link":
                W[b, i] = 0.5  # rigid centroid, or soft chord centre
            elif kind == "arc":  # chord centre + the arc's bulge
                W[b, i] = 0.5
                W[b, self.n_links + self.arc_links.index(i)] = 1.0
            elif kind == "ee":
                W[b, i] = 1.0
        return W


class AbstractRobot(eqx.Module):
    """A serial chain: a static structure (a :class:`ChainStructure`) plus array parameters, all
    pytree leaves.  The final subclasses are the planar :class:`Robot` and the spatial
    :class:`~hyriso_jax.spatial_robot.SpatialRobot`; what they share is here.

    Attributes:
        structure: static description (hashable; not a leaf).
        lengths: ``Float[Array, "n_links"]`` link lengths [m].
        values: ``Float[Array, "n_params"]`` physical parameters, named by ``structure.param_names``.
        gains: ``Float[Array, "n_groups"]`` actuator gains a_g (τ = A p).
        gravity: the gravity vector [m/s²], 2 entries (planar) or 3 (spatial).
    """

    structure: AbstractVar[ChainStructure]
    lengths: AbstractVar[Float[Array, " n_links"]]
    values: AbstractVar[Float[Array, " n_params"]]
    gains: AbstractVar[Float[Array, " n_groups"]]
    gravity: AbstractVar[Float[Array, " dim"]]

    @property
    def n_vars(self) -> int:
        return self.structure.n_vars

    @property
    def name(self) -> str:
        return self.structure.name

    def parameter_names(self) -> tuple[str, ...]:
        """Every numeric parameter by name: lengths ``L1..``, physical values, gains."""
        s = self.structure
        return tuple(f"L{i + 1}" for i in range(s.n_links)) + s.param_names + s.group_names

    def parameters(self) -> dict[str, Array]:
        """A ``{name: value}`` view of :meth:`parameter_names` (for printing and configs; a batch
        of robots gives arrays over the batch)."""
        s = self.structure
        out = {f"L{i + 1}": self.lengths[..., i] for i in range(s.n_links)}
        out.update({n: self.values[..., k] for k, n in enumerate(s.param_names)})
        out.update({n: self.gains[..., g] for g, n in enumerate(s.group_names)})
        return out

    def replace(self, **named: float | Array):
        """A copy with the named parameters (see :meth:`parameter_names`) replaced."""
        s = self.structure
        lengths, values, gains = self.lengths, self.values, self.gains
        for name, val in named.items():
            if name.startswith("L") and name[1:].isdigit() and 1 <= int(name[1:]) <= s.n_links:
                lengths = lengths.at[..., int(name[1:]) - 1].set(val)
            elif name in s.param_names:
                values = values.at[..., s.param_names.index(name)].set(val)
            elif name in s.group_names:
                gains = gains.at[..., s.group_names.index(name)].set(val)
            else:
                raise RobotError(
                    f"robot {s.name!r} has no parameter {name!r}; allowed: {', '.join(self.parameter_names())}"
                )
        return eqx.tree_at(lambda r: (r.lengths, r.values, r.gains), self, (lengths, values, gains))

    def astype(self, dtype):
        """The same robot with every array leaf cast to ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree.map(lambda x: jnp.asarray(x, dtype), self)

    @abc.abstractmethod
    def describe(self) -> str:
        """A human-readable summary (links, variables, parameters, Θ₂)."""


class Robot(AbstractRobot):
    """A planar HyRiSo robot: static structure plus array parameters (all pytree leaves).

    Attributes:
        structure: static description (hashable; not a leaf).
        lengths: ``Float[Array, "n_links"]`` link lengths [m].
        values: ``Float[Array, "n_params"]`` physical parameters, named by ``structure.param_names``.
        gains: ``Float[Array, "n_groups"]`` actuator gains a_g (τ = A p).
        gravity: ``Float[Array, "2"]`` gravity vector [m/s²] (zero: the paper's horizontal plane).
    """

    structure: RobotStructure = eqx.field(static=True)
    lengths: Float[Array, " n_links"]
    values: Float[Array, " n_params"]
    gains: Float[Array, " n_groups"]
    gravity: Float[Array, " 2"]

    def describe(self) -> str:
        """A human-readable summary (:func:`describe`)."""
        return describe(self)


# ---------------------------------------------------------------------------------------------
# Building and validating
# ---------------------------------------------------------------------------------------------


def check_finite(field: str, x, *, nan_only: bool = False):
    """Raise a ValueError naming ``field`` if the concrete array-like ``x`` holds NaN or ±inf
    (only NaN with ``nan_only``); traced values (a constructor called under ``jit``) are not
    checked.  For the constructors of references, subtasks and disturbances."""
    try:
        arr = np.asarray(x, dtype=float)
    except jax.errors.TracerArrayConversionError:
        return x
    bad = np.isnan(arr) if nan_only else ~np.isfinite(arr)
    if np.any(bad):
        raise ValueError(f"{field}: must be {'a number (not NaN)' if nan_only else 'finite'}, got {arr.tolist()}")
    return x


def _check_finite(field: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotError(f"{field}: expected a number, got {value!r}")
    value = float(value)
    if not np.isfinite(value):
        raise RobotError(f"{field}: must be finite, got {value}")
    return value


def _check_number(field: str, value, *, positive: bool) -> float:
    value = _check_finite(field, value)
    if positive and value <= 0:
        raise RobotError(f"{field}: must be > 0, got {value}")
    if not positive and value < 0:
        raise RobotError(f"{field}: must be >= 0, got {value}")
    return value


class _ParameterTable:
    """The entries of ``Robot.values`` as they are added: default per-link names (``m3``, ``I1``
    …) or the names of shared parameters, each shared one stored once, at its first use."""

    def __init__(self, shared: Mapping[str, float]):
        self.shared = shared
        self.names: list[str] = []
        self.values: list[float] = []
        self.used_shared: set[str] = set()

    def add(self, field: str, default_name: str, value: ParamValue, *, positive: bool) -> int:
        """The index of ``value`` in the table: a number is validated and appended under
        ``default_name``; a string must name a shared parameter (> 0 if ``positive``)."""
        if isinstance(value, str):
            return self._add_shared(field, value, positive=positive)
        self.names.append(default_name)
        self.values.append(_check_number(field, value, positive=positive))
        return len(self.names) - 1

    def _add_shared(self, field: str, value: str, *, positive: bool) -> int:
        shared = self.shared
        if value not in shared:
            raise RobotError(f"{field}: {value!r} is not a shared parameter; defined: {sorted(shared) or 'none'}")
        if positive and shared[value] <= 0:
            raise RobotError(f"shared.{value} (used by {field}): must be > 0, got {shared[value]}")
        if value in self.names:
            return self.names.index(value)
        self.used_shared.add(value)
        self.names.append(value)
        self.values.append(float(shared[value]))
        return len(self.names) - 1

    def check_complete(self) -> None:
        """Every shared parameter is used, and no name occurs twice."""
        unused = sorted(set(self.shared) - self.used_shared)
        if unused:
            raise RobotError(f"shared: {unused} defined but used by no link; refer to them by name or remove them")
        names = self.names
        if len(set(names)) != len(names):
            dup = sorted({x for x in names if names.count(x) > 1})
            raise RobotError(f"shared: parameter name(s) {dup} clash with default per-link names; rename them")


@dataclasses.dataclass
class _Chain:
    """Per-link data collected while walking the links (lists grow by one entry per link,
    ``var_group`` by one per configuration variable)."""

    kinds: list = dataclasses.field(default_factory=list)
    joints: list = dataclasses.field(default_factory=list)
    lengths: list = dataclasses.field(default_factory=list)
    joint_var: list = dataclasses.field(default_factory=list)
    bend_var: list = dataclasses.field(default_factory=list)
    var_group: list = dataclasses.field(default_factory=list)
    motor_idx: list = dataclasses.field(default_factory=list)
    mass_idx: list = dataclasses.field(default_factory=list)
    inertia_idx: list = dataclasses.field(default_factory=list)
    arc_mass: list = dataclasses.field(default_factory=list)


def _check_groups(groups: Mapping[str, float]) -> tuple[tuple[str, ...], list[float]]:
    """``(group names, gains)``: at least one group, every gain > 0."""
    if not groups:
        raise RobotError("groups: at least one actuator group (name = gain) is required")
    names = tuple(groups)
    return names, [_check_number(f"groups.{g}", groups[g], positive=True) for g in names]


def _check_shared(shared: Mapping[str, float]) -> None:
    """Every shared value is a number >= 0 (> 0 where a link uses it as a mass: checked on use)."""
    for key, val in shared.items():
        _check_number(f"shared.{key}", val, positive=False)


def _check_gravity(gravity) -> list[float]:
    if isinstance(gravity, (str, bytes)) or not hasattr(gravity, "__len__") or len(gravity) != 2:
        raise RobotError(f"gravity: expected 2 numbers [gx, gy], got {gravity!r}")
    return [_check_finite(f"gravity[{i}]", g) for i, g in enumerate(gravity)]


def _group_index(field: str, group, group_names: tuple[str, ...]) -> int:
    """The index of actuator group ``group`` (required: every configuration variable has one)."""
    if group is None:
        raise RobotError(f"{field}: missing; every configuration variable needs an actuator group, one of {list(group_names)}")
    if group not in group_names:
        raise RobotError(f"{field}: unknown actuator group {group!r}; allowed: {list(group_names)}")
    return group_names.index(group)


def _check_link_type(f: str, ln: LinkSpec) -> None:
    if ln.kind not in LINK_KINDS:
        raise RobotError(f"{f}.kind: unknown link kind {ln.kind!r}; allowed: {list(LINK_KINDS)}")
    if ln.joint not in JOINT_TYPES:
        raise RobotError(f"{f}.joint: unknown joint type {ln.joint!r}; allowed: {list(JOINT_TYPES)}")


def _add_variables(f: str, ln: LinkSpec, group_names: tuple[str, ...], chain: _Chain) -> None:
    """The link's configuration variables, in q order: the joint angle (revolute joints), then
    the bending angle θ (soft links), each with its actuator group."""
    if ln.joint == "revolute":
        chain.var_group.append(_group_index(f"{f}.joint_group", ln.joint_group, group_names))
        chain.joint_var.append(len(chain.var_group) - 1)
    else:
        if ln.joint_group is not None:
            raise RobotError(f"{f}.joint_group: a fixed joint has no actuator; remove it or use joint = 'revolute'")
        chain.joint_var.append(-1)
    if ln.kind == "soft":
        chain.var_group.append(_group_index(f"{f}.bending_group", ln.bending_group, group_names))
        chain.bend_var.append(len(chain.var_group) - 1)
    else:
        if ln.bending_group is not None:
            raise RobotError(f"{f}.bending_group: only soft links bend; remove it")
        chain.bend_var.append(-1)


def _check_kind_fields(f: str, ln: LinkSpec) -> None:
    """Fields that the link's kind does not have must be absent."""
    if ln.kind == "soft":
        if ln.inertia is not None:
            raise RobotError(f"{f}.inertia: a soft link's inertia follows from its mass and mass_model; remove it")
    else:
        for fld in ("stiffness", "damping", "mass_model"):
            if getattr(ln, fld) is not None:
                raise RobotError(f"{f}.{fld}: only soft links have {fld}; remove it")


def _arc_mass(f: str, ln: LinkSpec) -> bool:
    """Whether a soft link's mass lies along its arc (``mass_model``, default "chord_point")."""
    if ln.kind != "soft" or ln.mass_model is None:
        return False
    if not isinstance(ln.mass_model, str) or ln.mass_model not in MASS_MODELS:
        raise RobotError(f"{f}.mass_model: unknown mass model {ln.mass_model!r}; allowed: {list(MASS_MODELS)}")
    return ln.mass_model == "arc"


def _add_motor(f: str, i: int, ln: LinkSpec, table: _ParameterTable) -> int:
    """The parameter index of the motor at the link's base joint, or -1 (none, or link 1's base
    motor, which does not move: ignored, but it must still be valid)."""
    if ln.motor_mass is None:
        return -1
    if ln.joint != "revolute":
        raise RobotError(f"{f}.motor_mass: motors sit at revolute joints; this joint is fixed")
    if i == 0:
        if not isinstance(ln.motor_mass, str):
            _check_number(f"{f}.motor_mass", ln.motor_mass, positive=False)
        return -1
    return table.add(f"{f}.motor_mass", f"mm{i + 1}", ln.motor_mass, positive=False)


def _add_inertia(f: str, i: int, ln: LinkSpec, table: _ParameterTable) -> int:
    """The parameter index of a rigid link's rotational inertia (required), -1 for soft links."""
    if ln.kind != "rigid":
        return -1
    if ln.inertia is None:
        raise RobotError(f"{f}.inertia: missing; a rigid link needs its rotational inertia about the centroid (>= 0)")
    return table.add(f"{f}.inertia", f"I{i + 1}", ln.inertia, positive=False)


def _walk_links(links: Sequence[LinkSpec], group_names: tuple[str, ...], table: _ParameterTable) -> _Chain:
    """Validate every link and collect its variables and inertial parameters, in chain order
    (per link: motor at the base joint, link mass, link inertia)."""
    chain = _Chain()
    for i, ln in enumerate(links):
        f = f"links[{i}]"
        _check_link_type(f, ln)
        chain.kinds.append(ln.kind)
        chain.joints.append(ln.joint)
        chain.lengths.append(_check_number(f"{f}.length", ln.length, positive=True))
        _add_variables(f, ln, group_names, chain)
        _check_kind_fields(f, ln)
        chain.arc_mass.append(_arc_mass(f, ln))
        chain.motor_idx.append(_add_motor(f, i, ln, table))
        chain.mass_idx.append(table.add(f"{f}.mass", f"m{i + 1}", ln.mass, positive=True))
        chain.inertia_idx.append(_add_inertia(f, i, ln, table))
    return chain


def _add_soft_parameters(links: Sequence[LinkSpec], table: _ParameterTable) -> tuple[list[int], list[int]]:
    """``(damping_idx, stiffness_idx)`` per link (-1 for rigid links): every soft link's damping,
    then every soft link's stiffness (required, >= 0)."""
    out = {}
    for fld in ("damping", "stiffness"):
        idx = [-1] * len(links)
        for i, ln in enumerate(links):
            if ln.kind == "soft":
                val = getattr(ln, fld)
                if val is None:
                    raise RobotError(f"links[{i}].{fld}: missing; a soft link needs its bending {fld} (>= 0)")
                idx[i] = table.add(f"links[{i}].{fld}", f"{fld[0]}{i + 1}", val, positive=False)
        out[fld] = idx
    return out["damping"], out["stiffness"]


def _check_variables(group_names: tuple[str, ...], var_group: list[int]) -> None:
    """Every group actuates some variable, and there is at least one variable."""
    if len(set(var_group)) != len(group_names):
        unused_g = [g for k, g in enumerate(group_names) if k not in var_group]
        raise RobotError(f"groups: {unused_g} actuate no configuration variable; remove them")
    if not var_group:
        raise RobotError("links: the robot has no configuration variable (all joints fixed and all links rigid)")


def begin_chain(links: Sequence, groups: Mapping[str, float], shared: Mapping[str, float] | None):
    """``(group names, gains, parameter table)`` of a chain about to be built: at least one link,
    valid groups and shared values (for :func:`make_robot` and the spatial ``make_spatial_robot``)."""
    shared = dict(shared or {})
    if not links:
        raise RobotError("links: at least one link is required")
    group_names, gains = _check_groups(groups)
    _check_shared(shared)
    return group_names, gains, _ParameterTable(shared)


def make_robot(
    links: Sequence[LinkSpec],
    groups: Mapping[str, float],
    end_effector_mass: ParamValue | None = None,
    shared: Mapping[str, float] | None = None,
    gravity: Sequence[float] = (0.0, 0.0),
    name: str = "robot",
) -> Robot:
    """Build and validate a :class:`Robot` from link descriptions.

    Args:
        links: the chain from the base.
        groups: actuator group name → gain a_g (> 0), in group order.
        end_effector_mass: m* at the tip (≥ 0), or None for none.
        shared: name → value of physical parameters that several links refer to by name.
        gravity: the gravity vector (default zero).
        name: a label.

    The entries of ``Robot.values`` are, in order: per link its motor mass, mass and inertia,
    then m*, then every soft link's damping, then every soft link's stiffness (a shared
    parameter at its first use only).  The leaves are float64 arrays under ``jax_enable_x64``
    (float32 otherwise).

    Raises:
        RobotError: naming the offending field (``links[2].stiffness`` …) and what is allowed.
    """
    group_names, gains, table = begin_chain(links, groups, shared)
    grav = _check_gravity(gravity)
    chain = _walk_links(links, group_names, table)
    ee_idx = -1 if end_effector_mass is None else table.add("end_effector_mass", "m*", end_effector_mass, positive=False)
    damping_idx, stiffness_idx = _add_soft_parameters(links, table)
    table.check_complete()
    _check_variables(group_names, chain.var_group)

    structure = RobotStructure(
        name=name,
        kinds=tuple(chain.kinds),
        joints=tuple(chain.joints),
        joint_var=tuple(chain.joint_var),
        bend_var=tuple(chain.bend_var),
        var_group=tuple(chain.var_group),
        group_names=group_names,
        param_names=tuple(table.names),
        mass_idx=tuple(chain.mass_idx),
        inertia_idx=tuple(chain.inertia_idx),
        motor_idx=tuple(chain.motor_idx),
        damping_idx=tuple(damping_idx),
        stiffness_idx=tuple(stiffness_idx),
        ee_idx=ee_idx,
        arc_mass=tuple(chain.arc_mass) if any(chain.arc_mass) else (),
    )
    arr = lambda x: jnp.asarray(np.asarray(x, dtype=float))  # noqa: E731  (float64 only under x64)
    return Robot(structure, arr(chain.lengths), arr(table.values), arr(gains), arr(grav))


def theta(robot) -> Float[Array, " beta"]:
    """Θ₂ of ``robot``'s physical parameters (eq. 2): entry (φ_k, g) of
    ``structure.theta_layout`` is ``φ_k / a_g``.  Works for a batch of robots (leading axes on
    the leaves; the result is ``(..., β)``) and for a planar or a spatial robot
    (:class:`~hyriso_jax.spatial_robot.SpatialRobot`); a sampled plant gives its true Θ₂."""
    s = robot.structure
    k = np.array([k for k, _ in s.theta_layout], dtype=int)
    g = np.array([g for _, g in s.theta_layout], dtype=int)
    return robot.values[..., k] / robot.gains[..., g]


def describe(robot: Robot) -> str:
    """A human-readable summary of a robot (links, variables, parameters, Θ₂)."""
    s = robot.structure
    lines = [f"robot {s.name!r}: {s.n_links} links, α = {s.n_vars} configuration variables, β = {s.n_theta}"]
    for i in range(s.n_links):
        vs = []
        if s.joint_var[i] >= 0:
            vs.append(f"q{s.joint_var[i] + 1}=joint[{s.group_names[s.var_group[s.joint_var[i]]]}]")
        if s.bend_var[i] >= 0:
            vs.append(f"q{s.bend_var[i] + 1}=bend[{s.group_names[s.var_group[s.bend_var[i]]]}]")
        if i in s.arc_links:
            vs.append("(arc mass)")
        lines.append(f"  link {i + 1}: {s.kinds[i]:5s} {s.joints[i]:8s} L={float(robot.lengths[i]):g}  {' '.join(vs)}")
    params = robot.parameters()
    lines.append("  parameters: " + ", ".join(f"{k}={float(v):g}" for k, v in params.items()))
    lines.append(f"  gravity: {np.asarray(robot.gravity).tolist()}")
    th = np.asarray(theta(robot))
    lines.append("  Θ₂: " + ", ".join(f"{n}={v:g}" for n, v in zip(s.theta_names, th)))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Built-in designs
# ---------------------------------------------------------------------------------------------


def _from_design(design: Mapping) -> Robot:
    """A robot from a design table of :mod:`hyriso_jax.builtin_robots` (a packaged robot TOML)."""
    links = [LinkSpec(**ln) for ln in design["links"]]
    return make_robot(links, design["groups"], design.get("end_effector_mass"), design.get("shared"),
                      design.get("gravity", (0.0, 0.0)), name=design["name"])


def paper_robot() -> Robot:
    """The paper's 2R2S robot of Sec. V-A with its true parameters (α = 4, β = 13).

    Rigid, rigid, soft, soft; revolute, revolute, fixed, fixed; L = 1 m each;
    m = [0.3, 0.3, 0.51, 0.51] kg; I = 0.025 kg m²; motor mass 0.1 kg at the R-R joint;
    m* = 0.25 kg; shared k = 0.03, d = 0.05; A = diag(2, 2, 0.1, 0.1).
    """
    return _from_design(_designs.design("paper_2R2S"))


def rsrrss_robot() -> Robot:
    """Fig. 1(a): RSRRSS, every joint revolute and actuated (α = 9).

    Parameters (our choice, scaled from the paper's robot): rigid links L = 0.8 m, m = 0.3 kg,
    I = m L²/12; soft links L = 0.6 m, m = 0.3 kg, shared k = 0.03, d = 0.05; motor masses 0.1 kg
    at every revolute joint but the base; m* = 0.2 kg. Groups: "motor" (a = 2) for every joint,
    "bend" (a = 0.1) for every bending variable.
    """
    return _from_design(_designs.design("RSRRSS"))


def rrrrss_robot() -> Robot:
    """Fig. 1(b): RRRRSS, four actuated revolute joints, fixed R-S and S-S joints (α = 6).

    Parameters (our choice): rigid links L = 0.6 m, m = 0.25 kg, I = m L²/12; motor masses 0.1 kg
    at the three moving R-R joints; soft links L = 0.8 m, m = 0.4 kg, shared k = 0.03, d = 0.05;
    m* = 0.2 kg. Groups: "motor" (a = 2), "bend" (a = 0.1).
    """
    return _from_design(_designs.design("RRRRSS"))


BUILTIN_ROBOTS = {"paper_2R2S": paper_robot, "RSRRSS": rsrrss_robot, "RRRRSS": rrrrss_robot}


def builtin_robot(name: str) -> Robot:
    """A built-in design by name: one of ``BUILTIN_ROBOTS``."""
    if name not in BUILTIN_ROBOTS:
        raise RobotError(f"robot: unknown built-in {name!r}; allowed: {sorted(BUILTIN_ROBOTS)}")
    return BUILTIN_ROBOTS[name]()


def stack_robots(robots: Sequence[Robot]) -> Robot:
    """Stack robots of one structure into a batch (leading axis on every leaf) for ``jax.vmap``."""
    s0 = robots[0].structure
    for k, r in enumerate(robots):
        if r.structure != s0:
            raise RobotError(f"robots[{k}]: structure differs from robots[0]; only parameters may vary in a batch")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *robots)
