"""Reading and writing TOML files: the module through which the configuration layer touches
files on disk (the built-in robots' package data is read by :mod:`hyriso_jax.builtin_robots`,
at the model layer).

:func:`read_toml` parses one file, :func:`read_run_toml` resolves a run config's ``base = …``
chain, :func:`write_toml` writes a table with tomli-w.  Every error is a :class:`ConfigError`
naming the file.  What the tables mean is :mod:`hyriso_jax.config`'s business.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w


class ConfigError(ValueError):
    """A configuration file is malformed: the message names the file and the field."""


def read_toml(path: str | Path) -> dict[str, Any]:
    """The table of one TOML file; a :class:`ConfigError` naming the file if it is missing or
    not valid TOML."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_run_toml(path: str | Path) -> dict[str, Any]:
    """Read a run config (or a robot file), resolving ``base = "other.toml"`` (relative to the
    file) by deep merge: tables merge key by key, anything else (arrays included) is replaced."""
    path = Path(path)
    data = read_toml(path)
    seen = {path.resolve()}
    current = path  # each base is relative to the file that names it
    while "base" in data:
        base = data.pop("base")
        if not isinstance(base, str):
            raise ConfigError(f"{current}: base: expected the path of another TOML file, got {base!r}")
        base_path = (current.parent / base).resolve()
        if base_path in seen:
            raise ConfigError(f"{current}: base: circular reference to {base_path}")
        seen.add(base_path)
        data = _deep_merge(read_toml(base_path), data)
        current = base_path
    return data


def write_toml(table: Mapping[str, Any]) -> str:
    """``table`` as TOML text (tomli-w); inf and NaN are written as TOML's ``inf`` and ``nan``."""
    return tomli_w.dumps(_plain(table))


def _plain(x):
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "tolist"):
        return _plain(x.tolist())
    return x
