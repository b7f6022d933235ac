"""The package changes no process-wide state on its own and uses no private names of other
libraries: importing it and simulating leave ``os.environ`` and ``jax.config`` as they were,
``import hyriso_jax.cli`` imports neither jax nor equinox (so that the CLI can set
``EQX_ON_ERROR`` first), and the CLI's one setup function sets what it sets, in a fresh process
each time."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "hyriso_jax"
RUN_CONFIG = ROOT / "configs" / "paper" / "circle_adaptive.toml"


def _run(code: str, **env) -> dict:
    """Run ``code`` in a fresh interpreter (this checkout first on the path); its last stdout
    line, JSON, is returned."""
    base = {k: v for k, v in os.environ.items() if k not in ("EQX_ON_ERROR", "XLA_FLAGS")}
    base.update(PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), JAX_PLATFORMS="cpu",
                HYRISO_CACHE_DIR="off")
    base.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=base, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


IMPORT_AND_SIMULATE = f"""
import json, os
env_start = dict(os.environ)
import jax
jax.config.update("jax_enable_x64", True)  # the user's own choices, made before the snapshot
env_before, config_before = dict(os.environ), dict(jax.config.values)
import hyriso_jax as hj
after_import = dict(os.environ), dict(jax.config.values)
from hyriso_jax.config import load_run
from hyriso_jax.runner import with_horizon
rc = with_horizon(load_run({str(RUN_CONFIG)!r}), 0.2, 21)
traj = hj.simulate(rc.scenario, rc.solver)
jax.block_until_ready(traj)
after_simulate = dict(os.environ), dict(jax.config.values)
def diff(a, b):
    return {{k: [repr(a.get(k)), repr(b.get(k))] for k in set(a) | set(b) if a.get(k) != b.get(k)}}
print(json.dumps(dict(
    jax_import=diff(env_start, env_before),
    import_env=diff(env_before, after_import[0]), import_config=diff(config_before, after_import[1]),
    simulate_env=diff(env_before, after_simulate[0]), simulate_config=diff(config_before, after_simulate[1]),
    ts=len(traj.t), package=hj.__file__,
)))
"""


def test_importing_and_simulating_change_no_environment_variable_nor_jax_config():
    out = _run(IMPORT_AND_SIMULATE)
    assert out["package"].startswith(str(PACKAGE))
    assert out["ts"] == 21  # the short run did run
    assert out["import_env"] == {} and out["import_config"] == {}
    assert out["simulate_env"] == {} and out["simulate_config"] == {}
    assert out["jax_import"] == {}  # (jax itself: otherwise the comparison above starts too late)


def test_the_snapshot_would_see_a_change():
    """The comparison is not vacuous: the one documented call that sets process state shows up."""
    code = IMPORT_AND_SIMULATE.replace("import hyriso_jax as hj\n", "import hyriso_jax as hj\nhj.enable_cpu_loop_kernels()\n")
    out = _run(code)
    assert list(out["import_env"]) == ["XLA_FLAGS"] and out["import_config"] == {}


HEAVY = ("jax", "jaxlib", "equinox", "diffrax", "optax", "lineax", "optimistix")


def test_importing_the_cli_imports_neither_jax_nor_equinox():
    code = ("import json, sys; import hyriso_jax.cli, hyriso_jax; "
            f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))))")
    assert _run(code) == []


def test_lazy_exports_cover_the_public_names():
    """``from hyriso_jax import X`` and ``hyriso_jax.X`` for every name in ``__all__``, from its
    submodule; ``dir()`` lists them; an unknown name is an AttributeError."""
    import hyriso_jax as hj

    assert hj.__version__ and "__version__" in hj.__all__
    assert len(hj.__all__) == len(set(hj.__all__))
    for name in hj.__all__:
        if name == "__version__":
            continue
        module = sys.modules.get(f"hyriso_jax.{hj._MODULE_OF[name]}") or __import__(f"hyriso_jax.{hj._MODULE_OF[name]}",
                                                                                     fromlist=["_"])
        assert getattr(hj, name) is getattr(module, name), name
    assert set(hj.__all__) <= set(dir(hj))
    from hyriso_jax import Tsit5, simulate  # noqa: F401
    with pytest.raises(AttributeError, match="no_such_name"):
        hj.no_such_name  # noqa: B018


def test_submodules_are_attributes_after_importing_the_package():
    """As with the eager import before: ``import hyriso_jax`` then ``hyriso_jax.runner.…``."""
    code = ("import json, hyriso_jax as hj; "
            "print(json.dumps([hj.runner.__name__, hj.xla_flags.LOOP_KERNEL_OPTION, hasattr(hj, 'no_such_module')]))")
    assert _run(code) == ["hyriso_jax.runner", "xla_cpu_small_while_loop_byte_threshold", False]


SETUP = """
import json, os, sys
{before}
from hyriso_jax import cli
cli._setup_jax()
import equinox, jax
from hyriso_jax.programs import _error_mode
print(json.dumps(dict(mode=os.environ.get("EQX_ON_ERROR"), callbacks=_error_mode().startswith("callback"),
                      x64=jax.config.jax_enable_x64, flags=os.environ.get("XLA_FLAGS", ""),
                      cache=jax.config.jax_compilation_cache_dir)))
"""


@pytest.mark.parametrize(
    "before, env, mode, callbacks",
    [
        ("", {}, "nan", False),  # the CLI's choice, set before equinox is imported
        ("", {"EQX_ON_ERROR": "raise"}, "raise", True),  # the user's choice is kept
        ("import equinox", {}, None, True),  # in-process after equinox: nothing set, checks stay callbacks
        ("", {"HYRISO_CACHE_DIR": "off"}, None, True),  # no cache: no reason to change the mode
    ],
)
def test_the_cli_setup_sets_the_error_mode_before_equinox_is_imported(tmp_path, before, env, mode, callbacks):
    env = {"HYRISO_CACHE_DIR": str(tmp_path), **env}
    out = _run(SETUP.format(before=before), **env)
    assert (out["mode"], out["callbacks"]) == (mode, callbacks)
    assert out["x64"] is True and "xla_cpu_small_while_loop_byte_threshold" in out["flags"]
    assert out["cache"] == (None if env["HYRISO_CACHE_DIR"] == "off" else str(tmp_path))


_PRIVATE = re.compile(r"\b(?:jax|jaxlib|equinox|diffrax|optax|lineax|optimistix)\._(?!_)\w+")
# the one private name the package reads, version-gated, because JAX offers no public query
# (see xla_flags._backends_running)
_ALLOWED = {("xla_flags.py", "jax._src")}


def test_no_private_names_of_other_libraries():
    found = {(path.name, m.group()) for path in PACKAGE.rglob("*.py") for m in _PRIVATE.finditer(path.read_text())}
    assert found == _ALLOWED
