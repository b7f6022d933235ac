"""The built-in robot designs, read from the package's robot TOML files (package data,
``hyriso_jax/configs/robots/*.toml``; a checkout's ``configs`` is a link to ``hyriso_jax/configs``).
Those files are the one definition of each design: ``name``, ``groups`` (name → gain a_g),
``shared`` (name → value), ``end_effector_mass``, ``gravity`` and ``links`` (one table of
:class:`~hyriso_jax.robot.LinkSpec` fields per link, from the base); a spatial design (``space =
"spatial"``) has :class:`~hyriso_jax.spatial_robot.SpatialLinkSpec` fields and a 3-vector gravity.

:func:`hyriso_jax.robot.builtin_robot` builds them with :func:`~hyriso_jax.robot.make_robot`.
This module reads the files with :mod:`tomllib` and imports nothing from the package, so the
model layer can use it (the validating loader, :func:`hyriso_jax.config.load_robot`, is a higher
layer; ``tests/test_robot.py`` checks that both give the same robots).

:func:`configs_dir` is the folder of every shipped config (``paper``, ``robots``, ``sweeps``, ``fig1``, ``extended``,
``tuning``), found with :mod:`importlib.resources`, so that an installed wheel finds them too.
"""

from __future__ import annotations

import functools
import tomllib
from importlib.resources import files
from pathlib import Path

BUILTIN_NAMES = ("paper_2R2S", "RSRRSS", "RRRRSS", "spatial_2R2S")
CONFIG_KINDS = ("paper", "robots", "sweeps", "tuning", "fig1", "extended", "spatial")


def configs_dir() -> Path:
    """The shipped configs' folder, ``hyriso_jax/configs`` (a real folder: the package is
    installed unzipped, as pip installs wheels and as a checkout is)."""
    where = files(__package__) / "configs"
    path = Path(str(where))
    if not (path / "robots").is_dir():
        raise FileNotFoundError(f"{path}: the package's configs are missing (a zipped or incomplete install?)")
    return path


@functools.cache
def _read(name: str) -> dict:
    with (configs_dir() / "robots" / f"{name}.toml").open("rb") as fh:
        design = tomllib.load(fh)
    design.pop("description", None)  # documentation only
    spatial = design.pop("space", "planar") == "spatial"
    design.setdefault("gravity", (0.0, 0.0, 0.0) if spatial else (0.0, 0.0))
    return design


def design(name: str) -> dict:
    """The design table of a built-in robot (a fresh copy: callers may not change the cache)."""
    d = _read(name)
    return dict(d, groups=dict(d["groups"]), shared=dict(d.get("shared", {})), links=[dict(ln) for ln in d["links"]])

