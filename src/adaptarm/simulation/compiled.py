"""Compiled (numba) engine: the sampled-data loop of :mod:`adaptarm.simulation.sampled_loop`, compiled.

The loop's names are bound to the components' kernels (:meth:`.binding.LoopComponents.kernels`): the
model's :class:`~adaptarm.models.base.ModelKernels`, the controller's ``law_kernel`` and
``advance_kernel``, the trajectory's ``trajectory_kernel``, the effectiveness's ``delta_kernel``, the
actuation's ``sample_kernel`` and ``torque_kernel``, the sensor's ``measure_kernel`` and the joint
limits' ``limits_kernel`` (any component that provides them, the user's included).  The loop is
written to a module in :func:`cache_dir` that imports them by name, so numba caches its machine
code on disk; it is keyed by the kernels and the sources they reach, never by parameter values.
The Python engine runs the same file with the components' methods bound instead; the test-suite
checks that both engines agree to round-off, and :func:`first_samples_mismatch` checks it at run time
on the first samples of every compiled run.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import logging
import os
import sys
import sysconfig
import tempfile
import time
import warnings
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text
from .._kernel import HAVE_NUMBA, enable_numba
from ..actuators import chain as CH
from ..errors import ParameterError
from ..laws import kernels as K
from ..laws.controllers import Controller
from ..models.base import KernelModel
from ..trajectories.trajectories import smooth_sine_kernel
from . import binding as B
from . import loop_data as D
from . import plant as PL

enable_numba()  # this module exists to compile: the kernels must be callable from numba from here on


class NotCompilable(RuntimeError):
    """numba could not compile the loop for these components (the message says which and why)."""


log = logging.getLogger("adaptarm.compile")  # the CLI prints its INFO lines on stderr
_FAILED: dict[Any, str] = {}  # compilation failures, so a process does not retry them run after run
_ANNOUNCED: set[tuple[str, str]] = set()  # (module, function) whose first call this process has seen
COMPILED_FROM: dict[Any, str] = {}  # where each loop of this process came from (disk cache or memory)


# sources the compiled loop inlines: a change in any of them must not reuse old machine code
_DEPENDENCIES = (B.TEMPLATE, Path(D.__file__), Path(K.__file__), Path(CH.__file__), Path(PL.__file__), Path(inspect.getfile(KernelModel)),
                 Path(__file__).with_name("integrators.py"), Path(smooth_sine_kernel.__code__.co_filename),
                 Path(__file__).parent.parent / "_kernel.py")


def cache_dir() -> Path:
    """Where compiled loops are kept: ``$ADAPTARM_CACHE_DIR``, else ``$XDG_CACHE_HOME/adaptarm``, else
    ``~/.cache/adaptarm``."""
    root = os.environ.get("ADAPTARM_CACHE_DIR")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "adaptarm"


def _source_of(fn: Any) -> str:
    try:
        return inspect.getsource(fn)
    except (OSError, TypeError):
        code = getattr(fn, "__code__", None)  # no source: hash the bytecode and constants, not an address
        return repr((code.co_code, code.co_consts, code.co_names)) if code is not None else repr(fn)


# installed packages and the standard library: their code does not change under a user's feet
_THIRD_PARTY = tuple({str(Path(sysconfig.get_paths()[k]).resolve()) for k in ("purelib", "platlib", "stdlib")})


def _reachable_files(fns: Any) -> list[Path]:
    """Source files of the given kernels and of every function or module they reach through their
    globals (numba inlines callees and bakes module constants in as compile-time values), outside
    numpy and the standard library."""
    seen_files: dict[str, Path] = {}
    seen: set[int] = set()
    roots = {id(getattr(f, "py_func", f)) for f in fns}
    todo = list(fns)
    while todo:
        obj = todo.pop()
        obj = getattr(obj, "py_func", obj)  # a numba dispatcher: its Python function
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        try:
            path = Path(inspect.getsourcefile(obj) or "").resolve()
        except TypeError:
            continue
        if not path.is_file() or (id(obj) not in roots and str(path).startswith(_THIRD_PARTY)):
            continue
        seen_files.setdefault(str(path), path)
        names = getattr(getattr(obj, "__code__", None), "co_names", ()) if inspect.isfunction(obj) else ()
        scope = getattr(obj, "__globals__", None) or (vars(obj) if inspect.ismodule(obj) else {})
        for name in names or (scope if inspect.ismodule(obj) else ()):
            ref = scope.get(name)
            if inspect.isfunction(ref) or inspect.ismodule(ref) or hasattr(ref, "py_func"):
                todo.append(ref)
    return [seen_files[k] for k in sorted(seen_files)]



def loop_module(components: B.LoopComponents) -> tuple[Any, str]:
    """The compiled loop module for these components' kernels, and where it came from."""
    return _compile_cached(tuple(components.kernels().items()))


@lru_cache(maxsize=32)
def _compile_cached(named_items: tuple[tuple[str, Any], ...]) -> tuple[Any, str]:
    """The compiled module (``loop``, ``sample_period``, ``integrate_period``) for one set of kernels.

    Importable kernels get a generated module in :func:`cache_dir` with numba's on-disk cache, so only
    the first process on a machine compiles (about 15-20 s); others load the machine code.  Kernels
    that cannot be imported by name (closures, lambdas) are compiled in memory, once per process.
    """
    named = dict(named_items)
    lines = [B.import_line(fn, alias) for alias, fn in named.items()]
    template = B.template_source().replace("COMPILE = False", "COMPILE = True")
    if all(lines):
        digest = hashlib.sha256()
        given = [fn for fn in named.values() if fn is not None]
        files = sorted({*(_reachable_files(given)), *(path.resolve() for path in _DEPENDENCIES)})
        for part in [*lines, *(path.read_bytes() for path in files),
                     *(_source_of(fn) for fn in given), numba_version()]:
            digest.update(part if isinstance(part, bytes) else part.encode())
        key = digest.hexdigest()[:20]
        source = template.replace(B.PLACEHOLDER, "\n".join(lines)).replace("CACHE = False", "CACHE = True")
        try:
            folder = cache_dir()
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"sampled_loop_{key}.py"
            if not path.exists() or path.read_text() != source:
                atomic_write_text(path, source)
            return _load(f"adaptarm_sampled_loop_{key}", path, {}), f"disk cache {path}"
        except OSError as exc:  # an unwritable cache: compile in memory and say so
            where = f"in memory (cache folder not writable: {exc})"
    else:
        where = "in memory (kernels not importable by name, so not cached on disk)"
    fd, tmp = tempfile.mkstemp(suffix=".py", prefix="adaptarm_loop_")
    os.close(fd)
    try:
        Path(tmp).write_text(template.replace(B.PLACEHOLDER, "pass"))
        module = _load(f"adaptarm_sampled_loop_mem_{'_'.join(str(id(f)) for f in named.values())}", Path(tmp), named)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return module, where


def _load(name: str, path: Path, preset: dict[str, Any]) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    module.__dict__.update(preset)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def numba_version() -> str:
    import numba

    return str(numba.__version__)


def describe_components(components: B.LoopComponents) -> str:
    """The components a compiled loop is specialised for, in a few words."""
    parts = [f"model {components.model.name}", f"controller {components.controller.name}",
             type(components.trajectory).__name__, type(components.effectiveness).__name__,
             type(components.actuation).__name__]
    parts += [type(c).__name__ for c in (components.sensor, components.limits) if c is not None]
    return ", ".join(parts)


def _on_disk(module: Any, name: str) -> bool:
    """Whether numba has an on-disk cache index for ``module.name`` (then the first call loads it)."""
    path = Path(getattr(module, "__file__", "") or "")
    return path.is_file() and any((path.parent / "__pycache__").glob(f"{path.stem}.{name}-*.nbi"))


def first_call(module: Any, name: str, components: B.LoopComponents, *args: Any) -> None:
    """Compile (or load from the disk cache) ``module.name`` for ``args`` before its first call, and say
    so: on the ``adaptarm.compile`` logger (INFO; the CLI prints it on stderr), that it is compiling,
    when no disk cache holds it, and how long it took.  Later calls and loads from the cache say nothing.

    numba compiles in a worker thread while this thread waits in short joins: a Ctrl-C or SIGTERM
    during a compile of 15 s then stops the command at once.  (In the compiling thread itself, the
    ``KeyboardInterrupt`` can land in one of LLVM's ctypes callbacks, which swallow it: the run went on
    and exited 0.)  numba writes its cache files atomically, so an interrupted compile leaves none
    half-written.
    """
    import threading

    import numba

    fn = getattr(module, name)
    if not hasattr(fn, "compile") or not hasattr(fn, "overloads"):
        return
    structure = _structure(args)
    seen = _CALLED_WITH.setdefault(fn, set())
    if structure in seen:  # the same argument types as a call that found its code: numba.typeof costs ~1 ms
        return
    signature = tuple(numba.typeof(a) for a in args)
    if signature in fn.overloads:
        seen.add(structure)
        return
    key = (getattr(module, "__name__", "?"), name)
    announce = key not in _ANNOUNCED and not _on_disk(module, name)
    _ANNOUNCED.add(key)
    misses = sum(fn.stats.cache_misses.values())
    where = "once; cached on disk" if getattr(module, "CACHE", False) else "once per process: not cacheable"
    what = _WHAT.get(name, name)
    if announce:
        log.info("compiling %s for %s (%s) ...", what, describe_components(components), where)
    started = time.perf_counter()
    failure: list[BaseException] = []

    def work() -> None:
        try:
            fn.compile(signature)
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread, which raises it
            failure.append(exc)

    worker = threading.Thread(target=work, name=f"adaptarm-compile-{name}", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.05)  # a signal handler runs here, between joins
    if failure:
        raise failure[0]
    if announce or sum(fn.stats.cache_misses.values()) > misses:
        log.info("compiled %s in %.1f s", what, time.perf_counter() - started)
    seen.add(structure)


# per compiled function, the argument structures (:func:`_structure`) it has code for
_CALLED_WITH: dict[Any, set[Any]] = {}


def _structure(value: Any) -> Any:
    """What numba's type of ``value`` depends on, cheaply: an array's dtype, dimensions, layout, and
    whether it is writeable and aligned; a tuple's type (a named tuple's class) and its members'; any
    other value's type."""
    if isinstance(value, np.ndarray):
        flags = value.flags
        return (value.dtype.str, value.ndim, flags.c_contiguous, flags.f_contiguous, flags.writeable, flags.aligned)
    if isinstance(value, tuple):
        return (type(value), tuple(_structure(v) for v in value))
    return type(value)


_WHAT = {"loop": "the sampled-data loop", "sample_period": "the loop's sampling half",
         "integrate_period": "the loop's plant period", "measure": "the sensor", "continuous_rhs": "the closed loop's derivative"}


def run_compiled(components: B.LoopComponents, q0: np.ndarray, dq0: np.ndarray,
                 opts: Any) -> tuple[tuple[Any, ...], tuple[Any, ...], str]:
    """The compiled loop's ``t``, records and tallies (as :func:`.binding.run_loop`), the same over the
    run's first two samples recorded at every sample (for :func:`first_samples_mismatch`), and where
    its code came from.

    Raises :class:`NotCompilable` when numba cannot compile a kernel (the message names them all).
    """
    kernels = components.kernels()
    key = tuple(kernels.items())
    if key in _FAILED:
        raise NotCompilable(_FAILED[key])
    module, where = loop_module(components)
    from numba.core.errors import NumbaError, NumbaWarning

    args = B.loop_arguments(components, q0, dq0, opts, components.kernel_parameters())
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", NumbaWarning)
            first_call(module, "loop", components, args.params, args.schedule, args.state,
                       D.allocate_records(args.sizes, 1), D.allocate_tallies(args.sizes), 0, 0)
            out = B.run_loop(module.loop, args, opts)
            if int(opts.record_every) == 1:  # the run's own first rows are the first samples, row for row
                guard = out
            else:
                first = opts.model_copy(update={"t_final": min(opts.t_final, 2.0 * opts.period), "record_every": 1})
                guard = B.run_loop(module.loop, B.loop_arguments(components, q0, dq0, first, args.params), first)
    except NumbaError as exc:  # compiled on first call: a kernel outside numba's nopython subset
        first = next((line for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
        names = ", ".join(f"{alias} {getattr(fn, '__qualname__', fn)!s}" for alias, fn in kernels.items())
        uncounted = (" Where a kernel has an allocation-free form (a *_into kernel or forward_dynamics_into) the loop "
                     "compiles the code that calls it without reference counting: such a kernel must not allocate "
                     "an array." if getattr(module, "PLANT_WITHOUT_REFCOUNTS", False)
                     or getattr(module, "CONTROL_WITHOUT_REFCOUNTS", False) else "")
        _FAILED[key] = (f"one of the kernels cannot be compiled by numba (model {components.model.name!r}, controller "
                        f"model {components.controller.model.name!r}; kernels: {names}): {first.strip()[:300]}.{uncounted}")
        raise NotCompilable(_FAILED[key]) from None
    uncached = [str(w.message) for w in caught if "Cannot cache" in str(w.message)]
    if uncached:  # numba compiled it but cannot keep it: every process will compile again
        where = f"in memory (numba could not cache it: {uncached[0][:200]})"
    COMPILED_FROM[key] = where
    return out, guard, where


def first_samples_mismatch(python: D.LoopOutput, out: D.LoopOutput) -> str | None:
    """Compare the compiled loop's first samples with the Python engine's (``python``: the Python loop
    run over the same first samples).

    A cheap guard against compiled code that is not the user's (a stale disk cache, or a kernel whose
    globals changed after it was compiled): the records that :data:`~.loop_data.RECORDS` marks as
    guarded (plant and controller state, commanded, held and delivered torque, effectiveness and stage
    outputs) and the times must agree to 1e-8 relative.  It cannot see a kernel whose effect on those
    first samples is below that (a smooth-start trajectory is almost at rest there).  Returns what
    differs, or None.
    """
    pairs = [("time", python.t, out.t)] + [(r.guarded, getattr(python.records, r.name), getattr(out.records, r.name))
                                           for r in D.RECORDS if r.guarded]
    for name, want, got in pairs:
        want = np.asarray(want)
        got = np.asarray(got)[: want.shape[0]]
        scale = float(np.max(np.abs(want))) if want.size else 0.0
        if want.size and not np.allclose(got, want, rtol=1e-8, atol=1e-12 * max(scale, 1.0)):
            gap = float(np.max(np.abs(got - want)))
            return (f"the compiled {name} over the first samples differs from the Python engine's by {gap:.3g} "
                    "(a stale compiled cache, a kernel that reads globals changed since it was compiled, or a "
                    "component method that does not compute what its kernel does)")
    return None


def controller_step_function(controller: Controller, actuation: Any = None) -> Any:
    """The controller's sample and the actuation's, compiled, as a Python callable: the loop's own
    :func:`~adaptarm.simulation.sampled_loop.sample_period` through the same kernels.

    Without ``actuation`` it is ``step(x, q, dq, qd, dqd, ddqd, h) -> (tau, x_next, bound_hits)``.
    With one (the ideal one, the QArm's PWM chain with the linear torque-to-PWM law, or any actuation
    with kernels) it is ``step(x, q, dq, qd, dqd, ddqd, h, t, state) -> (tau, x_next, bound_hits,
    held, state_next, outputs, flags)``, with ``state`` the actuation's (``actuation.init()``; the rate
    limiter's previous duty for the PWM chain), ``outputs`` and ``flags`` one row per
    ``actuation.output_names`` and ``actuation.stage_names``; Lambda(t) comes from its effectiveness.

    For a real-time loop that calls the law from Python each sample (the object methods cost tens of
    microseconds of interpreter time).  Gains are read once, here: a controller changed afterwards
    needs a new step function.

    Raises
    ------
    ParameterError
        numba is missing, or the controller or the actuation has no compiled kernel (the message says why).
    """
    if not HAVE_NUMBA:
        raise ParameterError("controller", "cannot compile its step: numba is not installed (pip install 'adaptarm[fast]')")
    reason = B.component_reason("controller", controller)
    if reason:
        raise ParameterError("controller", f"cannot compile its step: {reason}")
    from ..actuators.effectiveness import ConstantEffectiveness
    from ..trajectories.trajectories import SmoothSine

    n = controller.n_joints
    act = actuation if actuation is not None else CH.IdealActuation(ConstantEffectiveness(np.zeros(n)))
    for role, obj in (("actuation", act), ("effectiveness", act.effectiveness)):
        reason = B.component_reason(role, obj)
        if reason:
            raise ParameterError("actuation", f"cannot compile its step: {reason}")
    components = B.LoopComponents(controller.model, controller, SmoothSine([0.0] * n, 1.0, 1.0), act)
    module, _where = loop_module(components)
    params = components.kernel_parameters()
    x0, a0, z = np.asarray(controller.init(), float), np.asarray(act.init(), float), np.zeros(n)
    first = (params, D.Schedule.of_period(1e-3, 1, controller.n_delta), 0.0, x0, a0, z, z, z, z, z)
    first_call(module, "sample_period", components, *first)  # compile (or load) it now, not in the first real call
    sample = _entry_point(module.sample_period, first)
    schedules: dict[float, D.Schedule] = {}

    def schedule_of(h: float) -> D.Schedule:
        if h not in schedules:
            schedules[h] = D.Schedule.of_period(h, 1, controller.n_delta)
        return schedules[h]

    sizes = {"x": x0.shape[0], "state": a0.shape[0], "q": n, "dq": n, "qd": n, "dqd": n, "ddqd": n}

    def vectors(**given: Any) -> list[np.ndarray]:
        """The arrays as the compiled call takes them (float64, contiguous), each of its length, or a
        ParameterError naming it: the compiled code does not check lengths."""
        out = []
        for name, value in given.items():
            arr = np.ascontiguousarray(value, dtype=np.float64)
            if arr.shape != (sizes[name],):
                raise ParameterError(name, f"must be a vector of {sizes[name]} entries, got shape {arr.shape}")
            out.append(arr)
        return out

    if actuation is None:

        def run(x: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
                h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            x, q, dq, qd, dqd, ddqd = vectors(x=x, q=q, dq=dq, qd=qd, dqd=dqd, ddqd=ddqd)
            out = sample(params, schedule_of(float(h)), 0.0, x, a0, q, dq, qd, dqd, ddqd)
            return out.tau, out.x, out.hits

        return run

    def run_with_actuation(x: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                           ddqd: np.ndarray, h: float, t: float, state: np.ndarray) -> tuple[np.ndarray, ...]:
        x, q, dq, qd, dqd, ddqd, state = vectors(x=x, q=q, dq=dq, qd=qd, dqd=dqd, ddqd=ddqd, state=state)
        out = sample(params, schedule_of(float(h)), float(t), x, state, q, dq, qd, dqd, ddqd)
        return out.tau, out.x, out.hits, out.held, out.a, out.outputs, out.flags

    return run_with_actuation


def _entry_point(dispatcher: Any, args: tuple[Any, ...]) -> Any:
    """The compiled code of ``dispatcher`` for the types of ``args``, called without numba's dispatch (which
    types every argument, the nested parameter tuples included, at each call: about half of a step's
    time); the dispatcher itself where numba does not expose it.  The caller passes arguments of
    exactly those types."""
    import numba

    compiled = getattr(dispatcher, "overloads", {}).get(tuple(numba.typeof(a) for a in args))
    entry = getattr(compiled, "entry_point", None)
    return entry if callable(entry) else dispatcher
