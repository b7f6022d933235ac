"""Traced programs kept on disk (``jax.export``), so that a new process skips tracing.

JAX's persistent compilation cache keeps compiled executables, but a new process still traces
and lowers the Python code to find its entry, which for the paper's closed loop is most of a
sweep's start.  A :class:`ProgramCache` keeps the lowered program itself (``jax.export``: its
StableHLO and the pytree structures of its inputs and outputs), so the next process reads it
instead of tracing and goes straight to compiling, which the persistent compilation cache then
answers.

A program is stored under a key of what its trace depends on:

- the function: its module and name, and a hash of the file that defines it;
- the inputs: their pytree structure, the ``repr`` of every non-array input (static fields,
  solver settings, device count), the shape and dtype of every array, and a hash of the file
  that defines every class among them that comes from outside this package and its
  dependencies (your own reference, controller or subtask class, say);
- the environment: the versions of Python, NumPy, jax, jaxlib, diffrax, equinox, lineax and
  optimistix; a hash of this package's source as imported; every ``jax.config`` value
  (``jax_enable_x64``, the PRNG implementation, the matmul precision, …); the equinox error
  mode (as the program equinox traces for one check, found through its public API); the
  backend and device count.

Changing numbers (parameters, gains, the seed) therefore reuses a program, and changing code,
settings or structure makes a new one.  Calls the key cannot describe are not cached and run
traced: a function that is a closure or a bound method (give it its state as arguments), one
whose source cannot be found (defined in ``python -c``), and inputs whose ``repr`` is not
faithful (it names a memory address, as functions' do, or abbreviates an array, as a static
array field's does).  A program that cannot be exported runs traced with a warning: equinox's
run-time checks are host callbacks unless ``EQX_ON_ERROR=nan`` is in the environment when
equinox is imported (the CLI sets it before it imports equinox, unless you chose a mode).  An
unreadable entry is traced again and replaced; an entry that cannot be written only costs a
warning.  Entries are written atomically, a few hundred kB each, and never removed: delete the
folder to reclaim the space.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import platform
import re
import warnings
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from ._atomic import atomic_write_bytes
from .xla_flags import compiler_options

_FORMAT = 2  # bump when the key or the file layout changes
_SUFFIX = ".jaxexport"
_PACKAGE = Path(__file__).resolve().parent
# code whose version (or, for this package, source) is in the key already
_KNOWN_ROOTS = frozenset({"builtins", "collections", "dataclasses", "enum", "functools", "typing", "numpy", "jax",
                          "jaxlib", "equinox", "diffrax", "lineax", "optimistix", "jaxtyping", "hyriso_jax"})
# reprs that do not pin the values down: equinox's short form of an array (shape and dtype),
# NumPy's (8 digits, and "..." for long arrays)
_ABBREVIATED = re.compile(r"\b(?:bool|[fiuc]\d+)\[[\d,]*\]|\.\.\.|\barray\(")


def _package_source() -> str:
    src = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        src.update(path.relative_to(_PACKAGE).as_posix().encode() + b"\0" + path.read_bytes())
    return src.hexdigest()


def _versions() -> str:
    parts = [f"python={platform.python_version()}"]
    for dist in ("numpy", "jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix"):
        try:
            parts.append(f"{dist}={version(dist)}")
        except PackageNotFoundError:
            parts.append(f"{dist}=?")
    return "\n".join(parts)


# Read once, when the package is imported: the source that runs, even if the files change later.
_ENVIRONMENT = f"{_versions()}\nhyriso_jax={_package_source()}"
@functools.cache
def _file_hash(path: str) -> str:
    """A file's hash at its first use in this process (its code was loaded by then)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _source_of(obj) -> str | None:
    """"-" for code in this package or its dependencies, else a hash of the file defining ``obj``
    (or of its source text, as in a notebook); None if neither can be found."""
    module = getattr(obj, "__module__", None) or ""
    if module.split(".")[0] in _KNOWN_ROOTS:
        return "-"
    try:
        path = inspect.getsourcefile(obj)
        if path and Path(path).is_file():
            return _file_hash(path)
        return hashlib.sha256(inspect.getsource(obj).encode()).hexdigest()
    except (TypeError, OSError):
        return None


def _error_check_program() -> str:
    """The program equinox traces for one run-time check (``eqx.error_if``) in this process, as
    text (memory addresses masked): how ``EQX_ON_ERROR``, which equinox reads when it is imported,
    shapes every traced program.  ``raise`` and ``breakpoint`` trace host callbacks, ``nan`` a
    branch to NaN, ``off`` nothing.  Found by tracing, through equinox's public API only, at each use."""
    text = str(jax.make_jaxpr(lambda x: eqx.error_if(x, x > 0, "probe"))(1.0))
    return re.sub(r"0x[0-9a-fA-F]+", "0x", text)


def _error_mode() -> str:
    """A short digest of :func:`_error_check_program` for the key, prefixed with ``callback``
    when the checks are host callbacks (then a program holding one cannot be exported)."""
    text = _error_check_program()
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    return f"callback:{digest}" if "callback" in text else digest


def _unwrapped(fn):
    return getattr(fn, "__wrapped__", fn)


def _name(fn) -> str:
    fn = _unwrapped(fn)
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', type(fn).__qualname__)}"


def program_key(fn: Callable, args: tuple) -> str | None:
    """The cache key of ``fn(*args)`` (a hex string), or None if the call cannot be keyed (see
    the module docstring: closures, bound methods, missing source, unfaithful reprs)."""
    inner = _unwrapped(fn)
    if not inspect.isfunction(inner) or inner.__closure__ or hasattr(fn, "__self__"):
        return None
    types, static_arrays = set(), []

    def visit(x):  # every node and leaf of the inputs
        types.add(type(x))
        if isinstance(x, eqx.Module):  # arrays in static fields are keyed by an abbreviating repr
            static_arrays.extend(getattr(x, f.name) for f in dataclasses.fields(x) if f.metadata.get("static")
                                 and any(eqx.is_array(v) for v in jax.tree.leaves(getattr(x, f.name))))
        return False

    jax.tree.flatten(args, is_leaf=visit)
    sources = sorted({f"{t.__module__}.{t.__qualname__}:{_source_of(t)}" for t in types})
    fn_source = _source_of(inner)
    if static_arrays or fn_source is None or any(s.endswith(":None") for s in sources):
        return None
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    static_leaves, static_tree = jax.tree.flatten(static)
    structure = "\n".join([str(treedef), str(static_tree),
                           *(f"{type(x).__module__}.{type(x).__qualname__}={x!r}" for x in static_leaves)])
    if " at 0x" in structure or _ABBREVIATED.search(structure):
        return None
    parts = [
        f"format={_FORMAT}",
        _name(fn),
        fn_source,
        structure,
        *sources,
        *(str(jax.typeof(x)) for x in leaves),
        _ENVIRONMENT,
        *(f"{k}={v!r}" for k, v in sorted(jax.config.values.items())),
        f"EQX_ON_ERROR={_error_mode()}",
        f"backend={jax.default_backend()}:{jax.device_count()}",
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:40]


class ProgramCache:
    """Call jit-compiled functions through programs exported to ``directory`` (see the module
    docstring): ``cache(fn, *args)`` returns what ``fn(*args)`` returns (the same compiled
    program; bit-identical in the tests).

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
                _warn(f"cannot read {path} ({type(exc).__name__}: {exc}); tracing the program again")
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree.flatten(dynamic)

        def flat(*arrays):
            return fn(*eqx.combine(jax.tree.unflatten(treedef, arrays), static))

        try:
            exported = export.export(jax.jit(flat))(*leaves)
        except (ValueError, NotImplementedError) as exc:
            if not any(w in str(exc).lower() for w in ("custom call", "callback", "serializ")):
                raise  # the function's own error
            return _unexportable(fn, exc, flat)
        try:
            data = bytes(exported.serialize())
        except Exception as exc:  # e.g. host callbacks
            return _unexportable(fn, exc, flat)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, data)
            path.chmod(0o644)  # a cache others may read (the temporary file was private)
        except OSError as exc:
            _warn(f"cannot write {path} ({type(exc).__name__}: {exc}); the program is not kept")
        # run what the next process will read: the serialized form (its outputs' weak types, say,
        # and so the keys of programs fed with them, are those of a warm start)
        return _runner(export.deserialize(bytearray(data)))


def _warn(message: str) -> None:
    warnings.warn(f"program cache: {message}", RuntimeWarning, stacklevel=4)


def _unexportable(fn, exc, flat) -> Callable:
    hint = (" (equinox's run-time checks are host callbacks here: set EQX_ON_ERROR=nan before equinox is "
            "imported)") if "callback" in str(exc) and _error_mode().startswith("callback") else ""
    _warn(f"cannot export {_name(fn)} ({type(exc).__name__}: {exc}){hint}; it runs traced, without the cache")
    return flat


def _runner(exported) -> Callable:
    """``exported.call``, jit-compiled; on as many devices as it was exported for (the key holds
    the device count, so an entry read from the cache always has enough)."""
    options = compiler_options() or None  # compiled as the traced entry point would be
    if exported.nr_devices == 1:
        return jax.jit(exported.call, compiler_options=options)
    # inputs replicated over the devices (the exported program shards them itself, by shard_map)
    mesh = jax.sharding.Mesh(np.array(jax.devices()[: exported.nr_devices]), ("devices",))
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.jit(exported.call, in_shardings=replicated, compiler_options=options)
