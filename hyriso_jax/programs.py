"""Traced programs kept on disk (``jax.export``), so that a new process skips tracing.

JAX's persistent compilation cache keeps compiled executables, but a new process still traces
and lowers the Python code to find its entry: for a sweep chunk of the paper's closed loop that
was 4–5 s of the 5.4 s before the first chunk computed (adaptive circle, B = 16, 2026-12-18).
A :class:`ProgramCache` keeps the lowered program itself (``jax.export``: its StableHLO and the
pytree structures of its inputs and outputs), so the next process reads it in milliseconds and
goes straight to compiling, which the persistent compilation cache then answers.

A program is stored under a key of everything its trace depends on: the function's module and
name; the pytree structure of the inputs and the ``repr`` of every non-array input (static
fields, solver settings, device count); the shape and dtype of every array input; the versions
of jax, jaxlib, diffrax, equinox, lineax and optimistix; a hash of this package's source; the
equinox error mode; the backend and device count; and, for a function defined outside this
package, a hash of the file that defines it.  Changing numbers (parameters, gains, the seed)
therefore reuses a program, and changing code or structure makes a new one, as long as the
function depends only on its arguments and on code in those files (not on closed-over values or
other modules of yours: give such a function its inputs as arguments).  A call whose
non-array inputs have no faithful ``repr`` (one naming a memory address, as functions have) is
not cached and runs traced, as does a function whose source cannot be found (one defined in
``python -c``); so is a program that cannot be exported (host callbacks, e.g.
equinox's run-time checks in their default ``EQX_ON_ERROR=raise`` mode), with a warning.  An
unreadable entry is traced again and replaced.  Entries are written atomically; each is a few
hundred kB, and nothing removes old ones: delete the folder to reclaim the space.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import warnings
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Callable

import equinox as eqx
import jax
import numpy as np

from .runner import atomic_write_bytes

_FORMAT = 1  # bump when the key or the file layout changes
_SUFFIX = ".jaxexport"


@functools.cache
def _environment() -> str:
    """The versions and source the traced programs depend on (fixed for a process)."""
    parts = []
    for dist in ("jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix"):
        try:
            parts.append(f"{dist}={version(dist)}")
        except PackageNotFoundError:
            parts.append(f"{dist}=?")
    src = hashlib.sha256()
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        src.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    parts.append(f"hyriso_jax={src.hexdigest()}")
    return "\n".join(parts)


def _error_mode() -> str:
    import equinox._errors as eqx_errors  # where the CLI sets it; equinox reads the env var at import

    return str(getattr(eqx_errors, "EQX_ON_ERROR", os.environ.get("EQX_ON_ERROR", "raise")))


def _defining_source(fn) -> str | None:
    """A hash of the source file that defines ``fn`` (or of its source text, e.g. in a notebook),
    so that editing it makes new programs; "-" inside this package (its source is in
    ``_environment``); None if the source cannot be found."""
    fn = getattr(fn, "__wrapped__", fn)
    try:
        path = Path(inspect.getsourcefile(fn) or "")
        if path.is_file():
            if Path(__file__).parent in path.resolve().parents:
                return "-"
            return hashlib.sha256(path.read_bytes()).hexdigest()
        return hashlib.sha256(inspect.getsource(fn).encode()).hexdigest()
    except (TypeError, OSError):
        return None


def _name(fn) -> str:
    fn = getattr(fn, "__wrapped__", fn)
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', type(fn).__qualname__)}"


def program_key(fn: Callable, args: tuple) -> str | None:
    """The cache key of ``fn(*args)`` (a hex string), or None if a non-array input has no
    faithful ``repr`` or the source of ``fn`` cannot be found."""
    source = _defining_source(fn)
    if source is None:
        return None
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    static_leaves, static_tree = jax.tree.flatten(static)
    parts = [
        f"format={_FORMAT}",
        _name(fn),
        source,
        str(treedef),
        str(static_tree),
        *(f"{type(x).__module__}.{type(x).__qualname__}={x!r}" for x in static_leaves),
        *(str(jax.typeof(x)) for x in leaves),
        _environment(),
        f"EQX_ON_ERROR={_error_mode()}",
        f"x64={jax.config.jax_enable_x64}",
        f"backend={jax.default_backend()}:{jax.device_count()}",
    ]
    text = "\n".join(parts)
    if " at 0x" in text:
        return None
    return hashlib.sha256(text.encode()).hexdigest()[:40]


class ProgramCache:
    """Call jit-compiled functions through programs exported to ``directory`` (see the module
    docstring).  ``cache(fn, *args)`` returns what ``fn(*args)`` returns, to the last bit.

    The object remembers the programs it has loaded, so keep one for the length of a job.
    """

    def __init__(self, directory: str | Path):
        self.directory = Path(directory).expanduser()
        self._programs: dict[str, Callable] = {}

    def path(self, fn: Callable, args: tuple) -> Path | None:
        """Where the program of ``fn(*args)`` is kept (None: not cacheable)."""
        key = program_key(fn, args)
        if key is None:
            return None
        return self.directory / f"{_name(fn).rsplit('.', 1)[-1].strip('_')}-{key}{_SUFFIX}"

    def __call__(self, fn: Callable, *args) -> Any:
        path = self.path(fn, args)
        if path is None:
            return fn(*args)
        run = self._programs.get(path.name)
        if run is None:
            run = self._programs[path.name] = self._load_or_export(path, fn, args)
        return run(*jax.tree.leaves(eqx.filter(args, eqx.is_array)))

    def _load_or_export(self, path: Path, fn: Callable, args: tuple) -> Callable:
        from jax import export

        if path.exists():
            try:
                return _runner(export.deserialize(bytearray(path.read_bytes())))
            except Exception as exc:  # truncated, or written by an incompatible jax
                warnings.warn(f"program cache: cannot read {path} ({type(exc).__name__}: {exc}); tracing the program "
                              "again", RuntimeWarning, stacklevel=3)
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree.flatten(dynamic)

        def flat(*arrays):
            return fn(*eqx.combine(jax.tree.unflatten(treedef, arrays), static))

        try:
            exported = export.export(jax.jit(flat))(*leaves)
            data = exported.serialize()
        except Exception as exc:
            hint = " (equinox's run-time checks are host callbacks unless EQX_ON_ERROR=nan)" if "callback" in str(exc) else ""
            warnings.warn(f"program cache: cannot export {_name(fn)} ({type(exc).__name__}: {exc}){hint}; it runs "
                          "traced, without the cache", RuntimeWarning, stacklevel=3)
            return flat
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, bytes(data))
        return _runner(exported)


def _runner(exported) -> Callable:
    """``exported.call``, jit-compiled; on as many devices as it was exported for."""
    if exported.nr_devices == 1:
        return jax.jit(exported.call)
    if jax.device_count() < exported.nr_devices:  # the key holds the device count: not reached from the cache
        raise ValueError(f"program cache: the program needs {exported.nr_devices} devices, this process has "
                         f"{jax.device_count()}")
    # inputs replicated over the devices (the exported program shards them itself, by shard_map)
    mesh = jax.sharding.Mesh(np.array(jax.devices()[: exported.nr_devices]), ("devices",))
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.jit(exported.call, in_shardings=replicated)
