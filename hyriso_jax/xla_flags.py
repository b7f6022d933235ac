"""Every XLA setting of the library, in one place: XLA:CPU loop kernels (an ``XLA_FLAGS`` entry),
the compile options of the entry points, and :func:`outside_loop_kernels`.

**Loop kernels.**  XLA:CPU runs a compiled while loop as a sequence of kernels ("thunks"), one
per fusion, and dispatches each one separately, so a solver loop with a small state at B = 1 is
dispatch-bound.  XLA's ``SmallWhileLoopHoistingPass`` instead compiles a small loop, nested loops
included, into one kernel (an ``xla_cpu_small_call`` in the compiled HLO); a loop counts as small
below a byte threshold (per iteration, by XLA's cost analysis) that is too low for the solver
loop by default, and within XLA's own limits on the number and size of the kernels it would
merge.  :func:`enable_cpu_loop_kernels` lifts the byte threshold, so that XLA's limits decide:
the solve of one trajectory (and of narrow vmapped batches) becomes one kernel, while wide
vmapped batches exceed the limits and are compiled as before.  The operations are the same
either way (only how XLA schedules them changes); the results agree to rounding, though not
always to the last bit (see the docs' design decisions).

**No import side effect.**  Like ``jax_enable_x64``, loop kernels are the caller's choice for
its process: importing the library or calling any other library function changes no
environment variable and no ``jax.config`` value.  :func:`enable_cpu_loop_kernels` is the one
library call that applies the setting (the CLI calls it; so do the experiments and the tests).
It adds an entry to ``XLA_FLAGS``, which XLA reads when JAX initialises its backends (at the
first computation); only the CPU backend reads the option, other backends skip
``xla_``-prefixed extra options.

**Compile options.**  The library's jit-compiled entry points (``simulate``, the batch, the
tuner's loss; decorated with :func:`filter_jit`) compile with :func:`compiler_options`: on a CPU,
XLA's older kernel emitters instead of its MLIR "fusion emitters"
(``xla_cpu_use_fusion_emitters=false``), because the fusion emitters build an MLIR context for
each of a program's many fusions, single-threaded, which makes the closed loop's compile markedly
slower, with the same results.  A compile option applies to one program, not the process, so it
needs no opt-in.  Unlike an ``XLA_FLAGS`` entry, which a jaxlib that does not know it would
reject by aborting the process, a compile option is checked by compiling a trivial program once;
if XLA refuses it, the library warns and compiles with XLA's defaults.
``--xla_cpu_use_fusion_emitters=…`` in your ``XLA_FLAGS`` is your choice and is kept (the
library then sets no option).  JAX accepts compile options only on the outermost jit, so called
inside your own ``jax.jit``, ``vmap`` or ``grad``, an entry point is a plain ``equinox.filter_jit``
and the outermost program's options apply.

``tests/test_xla_flags.py`` checks that each of the three still has its effect on the installed
JAX (``pyproject.toml`` bounds the versions); benchmark records hold the measurements.
"""

from __future__ import annotations

import functools
import os
import re
import warnings

LOOP_KERNEL_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = "--xla_backend_extra_options="
# XLA's limits on kernel count and size decide, not the bytes a loop touches per iteration
LOOP_KERNEL_THRESHOLD = 1 << 30


def with_cpu_loop_kernels(flags: str, threshold: int = LOOP_KERNEL_THRESHOLD) -> str:
    """``flags`` (an ``XLA_FLAGS`` string) with ``LOOP_KERNEL_OPTION=threshold`` among its backend
    extra options.  A value already there is the user's choice and is kept (``=0`` turns loop
    kernels off).  The entry joins the last ``--xla_backend_extra_options`` (a comma-separated
    ``key=value`` list) if there is one, rather than adding a second such flag that could
    replace the user's list."""
    if not isinstance(threshold, int) or isinstance(threshold, bool) or threshold < 0:
        raise ValueError(f"threshold: expected a whole number of bytes >= 0, got {threshold!r}")
    if LOOP_KERNEL_OPTION in flags:
        return flags
    entry = f"{LOOP_KERNEL_OPTION}={int(threshold)}"
    found = list(re.finditer(r"--xla_backend_extra_options=(\S*)", flags))
    if not found:
        return f"{flags} {_EXTRA}{entry}".strip()
    last = found[-1]
    merged = f"{last.group(1)},{entry}" if last.group(1) else entry
    return flags[: last.start()] + _EXTRA + merged + flags[last.end():]


def enable_cpu_loop_kernels(threshold: int = LOOP_KERNEL_THRESHOLD) -> bool:
    """Let XLA:CPU compile small solver loops into single kernels (see the module docstring): the
    one library call that changes process state, for the caller to make.

    Call it before JAX's first computation (importing jax and ``jax.config.update`` are fine):
    it sets ``os.environ["XLA_FLAGS"]``, which XLA reads when JAX initialises its backends.
    Returns True if the setting is in ``XLA_FLAGS`` for backends initialised from now on;
    False, with a warning and ``XLA_FLAGS`` unchanged, if this process's backends are already
    running without it.
    """
    before = os.environ.get("XLA_FLAGS", "")
    after = with_cpu_loop_kernels(before, threshold)  # validates threshold
    if after == before:
        return True
    if _backends_running():
        warnings.warn("enable_cpu_loop_kernels: JAX's backends are already initialised, so XLA_FLAGS is no longer "
                      "read; call it before the first JAX computation (right after importing jax)",
                      RuntimeWarning, stacklevel=2)
        return False
    os.environ["XLA_FLAGS"] = after
    return True


# The JAX versions whose private backend query _backends_running may read (pyproject.toml's range).
_BACKEND_QUERY_VERSIONS = ((0, 10), (0, 11))


def _backends_running() -> bool:
    """Whether JAX's backends are initialised, i.e. XLA has read ``XLA_FLAGS`` already.

    JAX has no public query for this: ``jax.extend.backend.backends()``, ``jax.devices()`` and
    ``jax.default_backend()`` all start the backends themselves, which would make
    :func:`enable_cpu_loop_kernels` too late by asking.  So this reads
    ``xla_bridge.backends_are_initialized`` (a read, no effect; the flag JAX itself checks before
    accepting ``jax_num_cpu_devices``), version-gated: only on the JAX versions in
    ``_BACKEND_QUERY_VERSIONS``, where it is known to exist and mean this; on any other JAX,
    False (assume not yet running: the flag is set, and an unread flag only costs speed).
    A public name, should JAX add one to ``jax.extend.backend``, is preferred."""
    import jax
    import jax.extend.backend as jex_backend

    public = getattr(jex_backend, "backends_are_initialized", None)
    if public is not None:  # pragma: no cover - not in the pinned JAX
        return bool(public())
    lo, hi = _BACKEND_QUERY_VERSIONS
    if not lo <= tuple(jax.__version_info__[:2]) < hi:  # pragma: no cover
        return False
    import importlib

    xla_bridge = importlib.import_module("jax._src.xla_bridge")  # private: see the docstring
    return bool(xla_bridge.backends_are_initialized())


FUSION_EMITTERS_OPTION = "xla_cpu_use_fusion_emitters"
# XLA:CPU debug options for the library's programs (see the module docstring)
CPU_COMPILER_OPTIONS = {FUSION_EMITTERS_OPTION: False}


@functools.cache
def compiler_options() -> dict:
    """The compile options of the library's entry points in this process: ``CPU_COMPILER_OPTIONS``
    on a CPU backend, unless ``XLA_FLAGS`` sets the option itself or XLA refuses it (a warning);
    ``{}`` on other backends.  Decided at the first call (it starts JAX's backends), then fixed,
    as the backends are.  It changes no process state."""
    import jax

    if jax.default_backend() != "cpu" or FUSION_EMITTERS_OPTION in os.environ.get("XLA_FLAGS", ""):
        return {}
    options = dict(CPU_COMPILER_OPTIONS)
    try:
        jax.jit(lambda x: x + 1, compiler_options=options).lower(0).compile()
    except Exception as exc:  # a jaxlib without the option: "No such compile option"
        warnings.warn(f"compiler_options: this jaxlib refuses {options} ({type(exc).__name__}: {exc}); the library "
                      "compiles with XLA's defaults", RuntimeWarning, stacklevel=2)
        return {}
    return options


# JAX's error for compile options on a nested jit (jax.jit(..., compiler_options=...) traced
# inside another jit): "`compiler_options` can only be passed to top-level `jax.jit`"
_NESTED_OPTIONS_ERROR = "can only be passed to top-level"


def _traced(args, kwargs) -> bool:
    """True if an input is a tracer: the call is inside a JAX transformation of its inputs."""
    import jax

    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))


class _FilterJit:
    """``equinox.filter_jit(fn, compiler_options=compiler_options())`` when called at the top
    level, built at the first such call, when the backend is known (importing the library starts
    no backend and compiles nothing).  Inside a trace (the user's own ``jax.jit``, ``vmap`` or
    ``grad``), it is plain ``equinox.filter_jit(fn)``: JAX accepts compile options only on the
    outermost jit, whose own options then apply.

    A call is inside a trace if one of its inputs is a ``jax.core.Tracer``; a call inside a
    ``jax.jit`` whose inputs are all constants to it (closed over) is not seen that way, so there
    the tuned program is tried and, on JAX's nested-options error, the call is made plain."""

    def __init__(self, fn):
        functools.update_wrapper(self, fn, updated=())
        self._jitted = {}

    def _jit(self, tuned: bool):
        if tuned not in self._jitted:
            import equinox as eqx

            options = compiler_options() if tuned else {}
            self._jitted[tuned] = eqx.filter_jit(self.__wrapped__, compiler_options=options or None)
        return self._jitted[tuned]

    def _call(self, method, args, kwargs):
        if not _traced(args, kwargs):
            try:
                return method(self._jit(True), args, kwargs)
            except ValueError as exc:
                if _NESTED_OPTIONS_ERROR not in str(exc):
                    raise
        return method(self._jit(False), args, kwargs)

    def __call__(self, *args, **kwargs):
        return self._call(lambda f, a, k: f(*a, **k), args, kwargs)

    def lower(self, *args, **kwargs):
        return self._call(lambda f, a, k: f.lower(*a, **k), args, kwargs)


def outside_loop_kernels(x):
    """``x``, passed through a sort of two copies of it: a loop whose body computes this is not
    compiled into one loop kernel (XLA:CPU does not hoist a loop that holds a sort), while the
    loops nested in it still can be.

    ``jax.lax.map`` over single trajectories would otherwise become one kernel with the solver
    loops of the sample, its sampling and its metrics in it, which LLVM then optimises as one
    large function on one thread: a much longer compile, for no faster run.  The value is ``x``
    exactly; on other backends the sort is one more tiny op."""
    import jax.numpy as jnp

    return jnp.sort(jnp.stack([x, x]))[0]


def filter_jit(fn):
    """Decorator for the library's entry points: ``equinox.filter_jit`` with
    :func:`compiler_options` at the top level (see :class:`_FilterJit`)."""
    return _FilterJit(fn)
