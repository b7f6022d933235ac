"""Packaging: the wheel ships the configs and the built-in robots as package data, ``hyriso
--version`` prints the package's version, and the shipped configs are found from any folder
(by path or by name) with their relative ``base`` / ``run`` paths resolved inside the package.

The wheel is built once (``pip wheel --no-deps``, from a copy of the sources so the checkout gets
no ``build/``), and only its file list and metadata are read: nothing is installed or compiled.
The install-and-reproduce check of a fresh venv is a CI step (``.ci/run``), not a test.
"""

import importlib.util
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import hyriso_jax
from hyriso_jax.builtin_robots import BUILTIN_NAMES, CONFIG_KINDS, configs_dir

ROOT = Path(__file__).resolve().parents[1]
PACKAGED = ROOT / "hyriso_jax" / "configs"


def _shipped() -> set[str]:
    """Every config file of the source tree, as a wheel names it."""
    return {f"hyriso_jax/configs/{p.relative_to(PACKAGED).as_posix()}" for p in PACKAGED.glob("*/*.toml")}


def _setuptools_new_enough() -> bool:
    if importlib.util.find_spec("setuptools") is None:
        return False
    import setuptools

    return int(setuptools.__version__.split(".")[0]) >= 77  # pyproject's build-system requirement


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "hyriso_jax", src / "hyriso_jax", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp_path_factory.mktemp("dist")
    # the build-system requirement from this environment if it has it, else pip's isolated build (from PyPI)
    isolation = ["--no-build-isolation"] if _setuptools_new_enough() else []
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", *isolation, "-w", str(dist), str(src)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (whl,) = dist.glob("hyriso_jax-*.whl")
    with zipfile.ZipFile(whl) as zf:
        yield zf


def test_wheel_ships_the_configs_and_robots(wheel):
    names = set(wheel.namelist())
    shipped = _shipped()
    assert {f"hyriso_jax/configs/{k}/" for k in CONFIG_KINDS} <= {n.rsplit("/", 1)[0] + "/" for n in shipped}
    assert shipped <= names, f"missing from the wheel: {sorted(shipped - names)}"
    for name in BUILTIN_NAMES:
        assert f"hyriso_jax/configs/robots/{name}.toml" in names
    # the paper's eight runs and their bases, the sweep and the tuning jobs
    from hyriso_jax.paper import RUN_NAMES

    for run in RUN_NAMES:
        assert f"hyriso_jax/configs/paper/{run}.toml" in names
    assert "hyriso_jax/configs/sweeps/circle_pm20.toml" in names
    assert "hyriso_jax/configs/tuning/circle_adaptive.toml" in names
    assert not any(n.startswith(("configs/", "tests/", "experiments/", "examples/")) for n in names)
    # the packaged files are the checkout's, byte for byte
    for n in shipped:
        assert wheel.read(n) == (ROOT / n).read_bytes(), n


def test_wheel_metadata_version_and_entry_point(wheel):
    meta = next(n for n in wheel.namelist() if n.endswith(".dist-info/METADATA"))
    fields = dict(line.split(": ", 1) for line in wheel.read(meta).decode().splitlines() if ": " in line)
    assert fields["Name"].replace("-", "_") == "hyriso_jax"
    assert fields["Version"] == hyriso_jax.__version__
    eps = wheel.read(meta.replace("METADATA", "entry_points.txt")).decode()
    assert "hyriso = hyriso_jax.cli:main" in eps


def test_version_is_defined_once():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in project["project"]["dynamic"] and "version" not in project["project"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "hyriso_jax.__version__"}


def test_hyriso_version_prints_the_package_version(tmp_path):
    proc = subprocess.run([sys.executable, "-c", "import sys; from hyriso_jax.cli import main; sys.exit(main())", "--version"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"hyriso {hyriso_jax.__version__}"


def test_checkout_configs_is_the_package_data():
    """The top-level configs/ of a checkout is a link to hyriso_jax/configs (one copy of each file)."""
    assert (ROOT / "configs").is_symlink()
    assert (ROOT / "configs").resolve() == PACKAGED.resolve() == configs_dir().resolve()


def test_shipped_configs_from_an_empty_folder(tmp_path, monkeypatch):
    """From a folder without configs/, the documented paths and the short names give the packaged
    files, and their relative base / run paths resolve inside the package."""
    from hyriso_jax.config import load_robot, load_run, load_sweep, load_tune, packaged_config
    from hyriso_jax.paper import default_config_dir

    monkeypatch.chdir(tmp_path)
    pkg = configs_dir().resolve()
    for spec in ("configs/paper/circle_adaptive.toml", "paper/circle_adaptive.toml", "paper/circle_adaptive"):
        assert packaged_config(spec).resolve() == pkg / "paper" / "circle_adaptive.toml"
    assert packaged_config("paper/nonexistent") == Path("paper/nonexistent")
    assert default_config_dir().resolve() == pkg / "paper"

    run = load_run("paper/circle_adaptive")  # its base _circle.toml, next to it in the package
    assert run.name == "circle_adaptive" and float(run.scenario.t1) == 24.0
    sweep = load_sweep("sweeps/circle_pm20", samples=4, chunk=4)  # run = "../paper/circle_adaptive.toml"
    assert Path(sweep.run.source).resolve() == pkg / "paper" / "circle_adaptive.toml"
    tune = load_tune("configs/tuning/circle_adaptive.toml")
    assert Path(tune.run_path).resolve() == pkg / "paper" / "circle_adaptive.toml"
    assert load_robot("robots/RSRRSS").structure == hyriso_jax.rsrrss_robot().structure


_LOADERS = {"paper": "load_run", "fig1": "load_run", "extended": "load_run", "spatial": "load_run", "robots": "load_robot", "sweeps": "load_sweep",
            "tuning": "load_tune"}


@pytest.mark.parametrize("name", sorted(p.relative_to(PACKAGED).with_suffix("").as_posix()
                                        for p in PACKAGED.glob("*/*.toml") if not p.name.startswith("_")))
def test_every_shipped_config_loads_by_name_from_an_empty_folder(name, tmp_path, monkeypatch):
    """Each shipped config (``_*.toml`` are bases, loaded through the configs that name them) loads
    by its short name from a folder without configs/, so its base / run / robot paths resolve
    inside the package.  Loading builds the objects and computes nothing."""
    from hyriso_jax import config

    assert set(_LOADERS) == set(CONFIG_KINDS)  # a new config kind needs its loader here
    monkeypatch.chdir(tmp_path)
    kind = name.split("/")[0]
    kw = {"samples": 4, "chunk": 4} if kind == "sweeps" else {}
    assert getattr(config, _LOADERS[kind])(name, **kw) is not None
