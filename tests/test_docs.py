"""The documentation: the config reference (docs/config.md) against the schema of
hyriso_jax.config, and the site's strict build (every link and cross-reference resolves).

Each key table of docs/config.md follows a marker comment ``<!-- keys: NAME -->`` and each table
of allowed values a marker ``<!-- values: NAME -->``; the first column of every row holds the
documented name in backticks.  The tests compare those sets with the code's: a key added to
the code without a row, or a row for a key that does not exist, fails.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import importlib.util
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG_PAGE = ROOT / "docs" / "config.md"

_MARKER = re.compile(r"<!--\s*(keys|values):\s*([\w.]+)\s*-->")
_FIRST_CELL = re.compile(r"^\|\s*`([^`]+)`\s*\|")


def _tables(path: Path = CONFIG_PAGE) -> dict[tuple[str, str], list[list[str]]]:
    """``{(keys|values, name): rows}``, each row its cells (first cell without backticks)."""
    out: dict[tuple[str, str], list[list[str]]] = {}
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = _MARKER.search(lines[i])
        if not m:
            i += 1
            continue
        tag = (m.group(1), m.group(2))
        assert tag not in out, f"{path.name}: table {tag} appears twice"
        i += 1
        while i < len(lines) and not lines[i].startswith("|"):
            i += 1
        rows = []
        while i < len(lines) and lines[i].startswith("|"):
            line = lines[i]
            i += 1
            cell = _FIRST_CELL.match(line)
            if cell is None:  # the header and the |---| line
                continue
            rows.append([cell.group(1)] + [c.strip() for c in line.strip().strip("|").split("|")[1:]])
        assert rows, f"{path.name}: table {tag} has no rows"
        out[tag] = rows
    return out


def _names(tag) -> set[str]:
    rows = TABLES[tag]
    names = [r[0] for r in rows]
    assert len(names) == len(set(names)), f"{tag}: a name is documented twice: {names}"
    return set(names)


TABLES = _tables()


@pytest.fixture(scope="module")
def cfg():
    import jax

    jax.config.update("jax_enable_x64", True)
    from hyriso_jax import config

    return config


def _allowed(exc: Exception) -> set[str]:
    """The ``allowed: [...]`` list of a ConfigError about an unknown key."""
    m = re.search(r"unknown key\(s\) \[[^\]]*\]; allowed: (\[[^\]]*\])", str(exc))
    assert m, f"not an unknown-key error: {exc}"
    return set(ast.literal_eval(m.group(1)))


def _probe(fn, *args) -> set[str]:
    """The keys a loader accepts, from its error for an unknown key ``__probe__``."""
    from hyriso_jax.config import ConfigError

    with pytest.raises(ConfigError) as info:
        fn(*args)
    return _allowed(info.value)


# --- key tables that are named sets in hyriso_jax.config -------------------------------------------


@pytest.mark.parametrize("tag, attr", [
    ("robot", "_ROBOT_KEYS"), ("links", "_LINK_KEYS"), ("run", "_RUN_KEYS"), ("controller", "_CTRL_KEYS"),
    ("solver", "_SOLVER_KEYS"), ("sweep", "_SWEEP_KEYS"), ("uncertainty", "_UNC_KEYS"), ("tune", "_TUNE_KEYS"),
    ("gains", "_GAIN_KEYS"), ("objective", "_OBJ_KEYS"), ("optimizer", "_OPT_KEYS"),
    ("tune.solver", "_TUNE_SOLVER_KEYS"), ("scenarios", "_SCENARIO_KEYS"), ("cluster", "_CLUSTER_KEYS"),
    ("links.spatial", "_SPATIAL_LINK_KEYS"),
])
def test_documented_keys_equal_the_schema(cfg, tag, attr):
    code = set(getattr(cfg, attr))
    doc = _names(("keys", tag))
    assert doc == code, (f"docs/config.md [{tag}] vs config.{attr}: undocumented {sorted(code - doc)}, "
                         f"documented but unknown {sorted(doc - code)}")


def test_every_key_table_is_checked():
    checked = {"robot", "links", "run", "controller", "solver", "sweep", "uncertainty", "tune", "gains", "objective",
               "optimizer", "tune.solver", "disturbance", "obstacles", "obstacles.points", "joint_limits", "joint_centring", "run.sweep",
               "uncertainty.q0", "uncertainty.disturbance", "uncertainty.obstacles", "scenarios", "cluster",
               "links.spatial"}
    checked |= {f"reference.{k}" for k in ("circle", "helix", "waypoints", "setpoint", "paper_circle", "paper_lines")}
    assert {name for kind, name in TABLES if kind == "keys"} == checked


def test_reference_kinds_and_their_keys(cfg):
    documented = {name.removeprefix("reference.") for kind, name in TABLES if kind == "keys" and name.startswith("reference.")}
    assert documented == set(cfg._REF_KEYS)
    for kind, keys in cfg._REF_KEYS.items():
        assert _names(("keys", f"reference.{kind}")) == keys, kind


# --- key tables whose sets live inside the loaders: ask the loaders -------------------------------


_RUN = {"robot": "paper_2R2S", "horizon": 1.0, "q0": [0.1, 0.2, 0.3, 0.4],
        "reference": {"kind": "setpoint", "point": [0.0, 3.0]}, "controller": {"kind": "nominal"}}


@pytest.mark.parametrize("table, extra", [
    ("disturbance", {"kind": "step", "force": [1.0, 0.0]}),
    ("obstacles", {"centers": [[0.5, 1.5]], "r": 0.3, "R": 0.7, "points": [{"link": 3, "sigma": 0.0}]}),
    ("joint_limits", {"q_min": [-1.0] * 4, "q_max": [1.0] * 4}),
    ("joint_centring", {"weight": 1.0}),
])
def test_run_subtables_equal_what_the_loader_accepts(cfg, table, extra):
    data = dict(_RUN, **{table: dict(extra, __probe__=1)})
    assert _names(("keys", table)) == _probe(cfg.run_from_dict, data, "probe.toml")


def test_obstacle_point_keys(cfg):
    data = dict(_RUN, obstacles={"centers": [[0.5, 1.5]], "r": 0.3, "R": 0.7,
                                 "points": [{"link": 3, "sigma": 0.0, "__probe__": 1}]})
    assert _names(("keys", "obstacles.points")) == _probe(cfg.run_from_dict, data, "probe.toml")


def test_sweep_table_of_a_run_config(cfg, tmp_path):
    from hyriso_jax.toml_io import write_toml

    path = tmp_path / "run.toml"
    path.write_text(write_toml(dict(_RUN, sweep={"uncertainty": {}, "__probe__": 1})))
    assert _names(("keys", "run.sweep")) == _probe(cfg.load_sweep, path)


@pytest.mark.parametrize("sub, body", [
    ("q0", {"halfwidth": 0.1}), ("disturbance", {}), ("obstacles", {"halfwidth": 0.1}),
])
def test_uncertainty_subtables_equal_what_the_loader_accepts(cfg, sub, body):
    from hyriso_jax.robot import paper_robot

    probe = {sub: dict(body, __probe__=1)}
    assert _names(("keys", f"uncertainty.{sub}")) == _probe(cfg.uncertainty_from_dict, probe, paper_robot())


# --- tables of allowed values --------------------------------------------------------------------


def test_solver_names(cfg):
    assert _names(("values", "solver.solver")) == set(cfg.SOLVERS)


def test_controller_kinds_and_the_gains_they_use(cfg):
    assert _names(("values", "controller.kind")) == set(cfg.CONTROLLERS)
    for row in TABLES[("values", "controller.kind")]:
        kind, cls_cell, gains_cell = row[0], row[1], row[2]
        cls, takes = cfg.CONTROLLERS[kind]
        assert set(re.findall(r"`(\w+)`", gains_cell)) == takes, kind
        assert cls.__name__ in cls_cell, kind


def test_layouts():
    from hyriso_jax.batch import LAYOUTS

    assert _names(("values", "layout")) == set(LAYOUTS)


def test_distributions_and_their_fields():
    from hyriso_jax.uncertainty import DISTRIBUTIONS

    assert _names(("values", "uncertainty.dist")) == set(DISTRIBUTIONS)
    for row in TABLES[("values", "uncertainty.dist")]:
        assert tuple(re.findall(r"`(\w+)`", row[1])) == DISTRIBUTIONS[row[0]], row[0]


def test_tunable_gains_and_their_shapes():
    from hyriso_jax.gains import TUNABLE

    assert _names(("values", "gains.name")) == set(TUNABLE)
    for row in TABLES[("values", "gains.name")]:
        assert tuple(re.findall(r"`(\w+)`", row[1])) == TUNABLE[row[0]], row[0]


def test_mass_models():
    from hyriso_jax.robot import MASS_MODELS

    assert _names(("values", "links.mass_model")) == set(MASS_MODELS)


def test_schedules():
    from hyriso_jax.tune import SCHEDULES

    assert _names(("values", "optimizer.schedule")) == set(SCHEDULES)


# --- documented defaults that are dataclass defaults -----------------------------------------------


def _literal(cell: str):
    m = re.fullmatch(r"`([^`]+)`", cell.strip())
    if not m:
        return None
    try:
        return ast.literal_eval(m.group(1))
    except (ValueError, SyntaxError):
        return None


@pytest.mark.parametrize("tag, dataclass_path, skip", [
    ("solver", "hyriso_jax.simulation.SolverConfig", {"solver", "rtol", "atol"}),  # (tolerances: per dtype, below)
    ("optimizer", "hyriso_jax.tune.OptimizerConfig", set()),
])
def test_documented_defaults_equal_the_dataclass_defaults(tag, dataclass_path, skip):
    module, name = dataclass_path.rsplit(".", 1)
    cls = getattr(importlib.import_module(module), name)
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    checked = 0
    for row in TABLES[("keys", tag)]:
        key, default = row[0], _literal(row[2])
        if key in skip or default is None:
            continue
        assert default == defaults[key], f"[{tag}] {key}: documented {default!r}, code {defaults[key]!r}"
        checked += 1
    assert checked >= 4


def test_documented_tolerance_defaults_per_dtype():
    """``rtol``/``atol`` default to None in the dataclass, resolved per dtype: the table gives
    both dtypes' values (`X` in float64, `Y` in float32)."""
    from hyriso_jax.simulation import DEFAULT_TOLERANCES, SolverConfig

    rows = {row[0]: row[2] for row in TABLES[("keys", "solver")]}
    for i, key in enumerate(("rtol", "atol")):
        assert getattr(SolverConfig(), key) is None
        found = dict((d, float(v)) for v, d in re.findall(r"`([^`]+)` in (float\d\d)", rows[key]))
        assert found == {d: t[i] for d, t in DEFAULT_TOLERANCES.items()}, (key, rows[key])


def test_documented_objective_defaults(cfg):
    from hyriso_jax.tune import make_objective

    obj = make_objective()
    for row in TABLES[("keys", "objective")]:
        assert math.isclose(_literal(row[2]), float(getattr(obj, row[0]))), row[0]


# --- the site -----------------------------------------------------------------------------------


def _mkdocs() -> list[str] | None:
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None:
        return None
    return [sys.executable, "-m", "mkdocs"]


@pytest.mark.skipif(_mkdocs() is None, reason="mkdocs / mkdocstrings not installed (pip install -e '.[docs]')")
def test_site_builds_strictly(tmp_path):
    """``mkdocs build --strict``: a broken link, a missing cross-reference or a docstring that
    does not render fails.  The package is found by the handler's ``paths: [.]`` (this checkout)."""
    cmd = _mkdocs() + ["build", "--strict", "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert res.returncode == 0, f"mkdocs build --strict failed:\n{res.stdout[-4000:]}\n{res.stderr[-8000:]}"
    site = tmp_path / "site"
    for page in ("index.html", "config/index.html", "performance/index.html", "api/controllers/index.html"):
        assert (site / page).is_file(), page
    perf = (site / "performance" / "index.html").read_text(encoding="utf-8")
    assert "benchmark-tables" not in perf  # the hook replaced its placeholder with the tables

