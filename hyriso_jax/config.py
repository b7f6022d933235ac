"""TOML → validated library objects.  The only module that reads configuration files.

Every error is a :class:`ConfigError` that names the file, the field and what is allowed, and is
raised before anything is computed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Mapping

from .robot import LinkSpec, Robot, RobotError, builtin_robot, make_robot, BUILTIN_ROBOTS


class ConfigError(ValueError):
    """A configuration file is malformed: the message names the file and the field."""


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _check_keys(where: str, table: Mapping[str, Any], allowed: set[str], required: set[str] = frozenset()):
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"{where}: missing required key(s) {missing}")


_LINK_KEYS = {f.name for f in LinkSpec.__dataclass_fields__.values()}
_ROBOT_KEYS = {"name", "description", "links", "groups", "shared", "end_effector_mass", "gravity"}


def robot_from_dict(data: Mapping[str, Any], source: str = "<robot>") -> Robot:
    """Build a robot from a parsed TOML table (see ``configs/robots/*.toml`` for the format).

    ``source`` names the file in error messages.
    """
    if "builtin" in data:
        _check_keys(source, data, {"builtin"})
        try:
            return builtin_robot(data["builtin"])
        except RobotError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    _check_keys(source, data, _ROBOT_KEYS, {"links", "groups"})
    links_raw = data["links"]
    if not isinstance(links_raw, list) or not links_raw:
        raise ConfigError(f"{source}: links: expected a non-empty array of tables [[links]]")
    links = []
    for i, ln in enumerate(links_raw):
        where = f"{source}: links[{i}]"
        if not isinstance(ln, dict):
            raise ConfigError(f"{where}: expected a table")
        _check_keys(where, ln, _LINK_KEYS, {"kind", "joint", "length", "mass"})
        links.append(LinkSpec(**ln))
    groups = data["groups"]
    if not isinstance(groups, dict):
        raise ConfigError(f"{source}: groups: expected a table of group name = gain")
    try:
        return make_robot(
            links,
            groups,
            end_effector_mass=data.get("end_effector_mass"),
            shared=data.get("shared", {}),
            gravity=data.get("gravity", (0.0, 0.0)),
            name=data.get("name", Path(source).stem),
        )
    except RobotError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_robot(path_or_name: str | Path) -> Robot:
    """A robot from a TOML file, or a built-in by name (one of ``BUILTIN_ROBOTS``)."""
    if isinstance(path_or_name, str) and path_or_name in BUILTIN_ROBOTS:
        return builtin_robot(path_or_name)
    return robot_from_dict(read_toml(path_or_name), str(path_or_name))
