"""Compiled (numba) sampled-data engine.

The loop (:mod:`adaptarm.simulation._sampled_loop`) is the sampled-data loop of
:mod:`adaptarm.simulation.simulator` compiled with numba, cached on disk (:func:`cache_dir`).
It calls the *same* kernels as the Python objects: the model's
:class:`~adaptarm.models.base.ModelKernels`, the controller's ``law_kernel`` and ``advance_kernel``,
the trajectory's ``trajectory_kernel`` and the effectiveness's ``delta_kernel`` (any component that
provides them, the user's included), RK4, the actuator-stage kernels of
:mod:`adaptarm.actuators.chain` and the plant kernels of :mod:`adaptarm.simulation.plant`; only the
loop bookkeeping is written there, and the test-suite checks that both engines agree to round-off.
The actuation is the ideal one or the PWM chain with the linear torque-to-PWM law; sensing is exact
or encoder quantisation with the speed channel; joint limits are supported."""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import sysconfig
import tempfile
import warnings
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text
from .._kernel import HAVE_NUMBA
from ..actuators import chain as CH
from ..actuators.effectiveness import Effectiveness, constant_delta
from ..errors import SimulationDiverged
from ..laws import kernels as K
from ..laws.controllers import Controller
from ..models.base import KernelModel, ModelKernels
from ..trajectories.trajectories import SmoothSine, Trajectory, smooth_sine, smooth_sine_kernel
from . import plant as PL

_SIGNALS = ("tau", "q", "dq", "controller state")


class NotCompilable(RuntimeError):
    """numba could not compile the loop for these components (the message says which and why)."""


_FAILED: dict[Any, str] = {}  # compilation failures, so a process does not retry them run after run
COMPILED_FROM: dict[Any, str] = {}  # where each loop of this process came from (disk cache or memory)


def _overridden(obj: Any, base: type, methods: tuple[str, ...]) -> str | None:
    """The first of ``methods`` that ``obj`` replaces (in a subclass or on the instance), else None.

    The compiled loop calls the base class's kernels; a replaced method has no kernel there, so
    compiling it would silently run the base class's law instead of the user's.
    """
    own = vars(obj) if hasattr(obj, "__dict__") else {}
    for name in methods:
        if name in own:
            return f"{type(obj).__name__}.{name} (set on the instance)"
        if getattr(type(obj), name, None) is not getattr(base, name, None):
            return f"{type(obj).__name__}.{name}"
    return None


def _controller_reason(controller: Controller) -> str | None:
    """Why ``controller`` cannot run compiled, or None: its law must be its kernels."""
    name = type(controller).__name__
    if controller.law_kernel is None:
        return f"controller {name} ({controller.name!r}) has no compiled kernel (law_kernel is not set)"
    hit = _overridden(controller, Controller, ("evaluate", "advance"))
    if hit:
        return f"controller {hit} overrides the kernel-based method without a compiled kernel"
    for attr in ("law_kernel", "advance_kernel"):
        if _import_line(getattr(controller, attr), "x") is None:
            return f"controller {name}.{attr} is not a module-level function (numba cannot cache it)"
    try:
        controller.kernel_parameters()
    except NotImplementedError as exc:
        return f"controller {name}: {exc}"
    return None


def _kernel_component_reason(role: str, obj: Any, attr: str, base: type, methods: tuple[str, ...]) -> str | None:
    """Why a trajectory or effectiveness cannot run compiled, or None: its methods must be its kernel."""
    name = type(obj).__name__
    fn = getattr(obj, attr, None)
    if fn is None:
        return f"{role} {name} has no compiled kernel ({attr} is not set)"
    hit = _overridden(obj, base, methods)
    if hit:
        return f"{role} {hit} overrides the kernel-based method without a compiled kernel"
    if _import_line(fn, "x") is None:
        return f"{role} {name}.{attr} is not a module-level function (numba cannot cache it)"
    try:
        obj.kernel_parameters()
    except NotImplementedError as exc:
        return f"{role} {name}: {exc}"
    return None


def supports(
    controller: Controller, trajectory: Trajectory, actuation: Any, sensor: Any = None, limits: Any = None
) -> str | None:
    """None if the compiled engine can run exactly this combination, else which component keeps it on Python.

    Every component must be one of the kinds the compiled loop implements, with none of its methods
    replaced: a subclass that overrides a method (for example ``evaluate``) has no compiled kernel,
    and running the parent's kernel instead would give the parent's answer without a word.  A
    controller is compiled through its ``law_kernel`` and ``advance_kernel``.
    """
    if not HAVE_NUMBA:
        return "numba is not installed (pip install 'adaptarm[fast]')"
    reason = _controller_reason(controller)
    if reason:
        return reason
    reason = _kernel_component_reason("trajectory", trajectory, "trajectory_kernel", Trajectory, ("evaluate",))
    if reason:
        return reason
    lam = actuation.effectiveness
    reason = _kernel_component_reason("effectiveness", lam, "delta_kernel", Effectiveness, ("delta", "apply", "diagonal"))
    if reason:
        return reason
    replaced = (
        _overridden(lam, type(lam), ("delta", "apply", "diagonal", "delta_many"))
        or _overridden(actuation, type(actuation), ("sample", "torque", "init"))
        or (sensor is not None and _overridden(sensor, type(sensor), ("measure", "init", "quantise")))
        or (limits is not None and _overridden(limits, type(limits), ("apply",)))
    )
    if isinstance(actuation, CH.PWMActuation):
        for part, methods in ((actuation.conversion, ("duty",)), (actuation.saturation, ("apply",)),
                              (actuation.rate_limiter, ("apply", "init")), (actuation.motor, ("torque",))):
            replaced = replaced or _overridden(part, type(part), methods)
    if replaced:
        return f"{replaced} is replaced, and the compiled loop would not call it"
    if type(actuation) not in (CH.IdealActuation, CH.PWMActuation):
        return f"actuation {type(actuation).__name__} has no compiled kernel"
    if isinstance(actuation, CH.PWMActuation):
        if type(actuation.conversion) is not CH.LinearTorqueToPWM:
            return f"torque-to-PWM {type(actuation.conversion).__name__} has no compiled kernel (only the linear law)"
        for part, base in ((actuation.saturation, CH.Saturation), (actuation.rate_limiter, CH.RateLimiter),
                           (actuation.motor, CH.Motor)):
            if type(part) is not base:
                return f"actuator stage {type(part).__name__} has no compiled kernel"
    if sensor is not None:
        if type(sensor) is not PL.Sensor:
            return f"sensor {type(sensor).__name__} has no compiled kernel"
        if sensor.velocity != "speed":
            return "sensor velocity='difference' has no compiled kernel (only the speed channel)"
    if limits is not None and type(limits) is not PL.JointLimits:
        return f"joint limits {type(limits).__name__} have no compiled kernel"
    return None


_TEMPLATE = Path(__file__).with_name("_sampled_loop.py")
_PLACEHOLDER = ("inertia = coriolis = gravity = friction = regressor = controller_law = controller_advance = "
                "trajectory_evaluate = effectiveness_delta = None  # @kernels: replaced by the generated imports")
# sources the compiled loop inlines: a change in any of them must not reuse old machine code
_DEPENDENCIES = (_TEMPLATE, Path(K.__file__), Path(CH.__file__), Path(PL.__file__), Path(inspect.getfile(KernelModel)),
                 Path(__file__).with_name("integrators.py"), Path(smooth_sine_kernel.__code__.co_filename))


def cache_dir() -> Path:
    """Where compiled loops are kept: ``$ADAPTARM_CACHE_DIR``, else ``$XDG_CACHE_HOME/adaptarm``, else
    ``~/.cache/adaptarm``."""
    root = os.environ.get("ADAPTARM_CACHE_DIR")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "adaptarm"


def _import_line(fn: Any, alias: str) -> str | None:
    """``from module import name as alias`` if ``fn`` is importable by its name, else None."""
    module = sys.modules.get(getattr(fn, "__module__", "") or "")
    name = getattr(fn, "__qualname__", "")
    if module is None or "." in name or "<" in name or getattr(module, name, None) is not fn:
        return None
    return f"from {module.__name__} import {name} as {alias}"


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


def _compile(kernels: ModelKernels, regressor: Any, law: Any, advance: Any, trajectory: Any = smooth_sine,
             delta: Any = constant_delta) -> tuple[Any, str]:
    """See :func:`_compile_cached` (the defaults are spelled out so that equal requests share one entry)."""
    return _compile_cached(kernels, regressor, law, advance, trajectory, delta)


@lru_cache(maxsize=16)
def _compile_cached(kernels: ModelKernels, regressor: Any, law: Any, advance: Any, trajectory: Any,
                    delta: Any) -> tuple[Any, str]:
    """The compiled module (``loop``, ``inertia_many``) for one plant's kernels and the controller's
    regressor, and where it came from.

    Importable kernels get a generated module in :func:`cache_dir` with numba's on-disk cache, so only
    the first process on a machine compiles (about 15-20 s); others load the machine code.  Kernels
    that cannot be imported by name (closures, lambdas) are compiled in memory, once per process.
    """
    named = {"inertia": kernels.inertia, "coriolis": kernels.coriolis, "gravity": kernels.gravity,
             "friction": kernels.friction, "regressor": regressor, "controller_law": law,
             "controller_advance": advance, "trajectory_evaluate": trajectory, "effectiveness_delta": delta}
    lines = [_import_line(fn, alias) for alias, fn in named.items()]
    template = _TEMPLATE.read_text()
    if _PLACEHOLDER not in template:  # pragma: no cover - guards edits of the template
        raise RuntimeError("the compiled-loop template lost its kernel placeholder line")
    if all(lines):
        digest = hashlib.sha256()
        files = sorted({*(_reachable_files(named.values())), *(path.resolve() for path in _DEPENDENCIES)})
        for part in [*lines, *(path.read_bytes() for path in files),
                     *(_source_of(fn) for fn in named.values()), numba_version()]:
            digest.update(part if isinstance(part, bytes) else part.encode())
        key = digest.hexdigest()[:20]
        source = template.replace(_PLACEHOLDER, "\n".join(lines)).replace("CACHE = False", "CACHE = True")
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
        Path(tmp).write_text(template.replace(_PLACEHOLDER, "pass"))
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


def run_sampled_compiled(
    model: KernelModel, ctrl: Controller, traj: Trajectory, act: Any,
    q0: np.ndarray, dq0: np.ndarray, opts: Any, sensor: Any = None, limits: Any = None,
) -> tuple[np.ndarray, ...]:
    """Same outputs as the Python sampled loop: ``t, z, x, tau, held, applied, flags, stops, hits``."""
    n = model.n_joints
    lam: Effectiveness = act.effectiveness
    pwm = isinstance(act, CH.PWMActuation)
    ones = np.ones(n)
    if pwm:
        conv, motor, pwm_limit, pwm_rate = _pwm_arguments(act)
        duty0 = act.init()
    else:
        conv = (ones, ones, np.ones(3))
        motor = (ones, np.array([1.0, 1.0, 1.0, 0.0]))
        pwm_limit, pwm_rate, duty0 = np.inf, np.inf, np.zeros(n)
    key = (model.kernels, ctrl.model.kernels.regressor, ctrl.law_kernel, ctrl.advance_kernel, traj.trajectory_kernel,
           lam.delta_kernel)
    if key in _FAILED:
        raise NotCompilable(_FAILED[key])
    module, where = _compile(*key)
    loop = module.loop
    lo = limits.lower if limits is not None else np.full(n, -np.inf)
    hi = limits.upper if limits is not None else np.full(n, np.inf)
    from numba.core.errors import NumbaError, NumbaWarning

    args = (
        model.theta, ctrl.model.theta, np.concatenate((q0, dq0)), ctrl.init(), opts.n_samples, opts.period, opts.substeps,
        traj.kernel_parameters(), lam.kernel_parameters(),
        ctrl.kernel_parameters(), ctrl.n_delta, opts.state_bound,
        pwm, conv, motor, float(pwm_limit), float(pwm_rate), duty0,
        sensor.step if sensor is not None else 0.0, limits is not None, lo, hi,
    )
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", NumbaWarning)
            (z_rec, x_rec, tau_rec, held_rec, applied_rec, flags, stops, hits, bad_k, code, peak) = loop(*args)
    except NumbaError as exc:  # compiled on first call: a kernel outside numba's nopython subset
        first = next((line for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
        _FAILED[key] = (f"one of the kernels cannot be compiled by numba (model {model.name!r}, controller model "
                        f"{ctrl.model.name!r}, controller {ctrl.law_kernel.__name__} / {ctrl.advance_kernel.__name__}, "
                        f"trajectory {getattr(traj.trajectory_kernel, '__name__', '?')}, effectiveness "
                        f"{getattr(lam.delta_kernel, '__name__', '?')}): {first.strip()[:300]}")
        raise NotCompilable(_FAILED[key]) from None
    uncached = [str(w.message) for w in caught if "Cannot cache" in str(w.message)]
    if uncached:  # numba compiled it but cannot keep it: every process will compile again
        where = f"in memory (numba could not cache it: {uncached[0][:200]})"
    t = np.arange(opts.n_samples + 1) * opts.period
    if bad_k >= 0:
        raise SimulationDiverged(float(t[bad_k]), _SIGNALS[code], float(peak), opts.state_bound)
    flags = flags if pwm else np.zeros((t.shape[0], 0, n))
    COMPILED_FROM[key] = where
    return (t, z_rec, x_rec, tau_rec, held_rec, applied_rec, flags, stops, hits), where


def first_samples_mismatch(python: tuple[np.ndarray, ...], out: tuple[np.ndarray, ...]) -> str | None:
    """Compare the compiled loop's first samples with the Python engine's (``python``: the Python loop
    run over the same first samples).

    A cheap guard against compiled code that is not the user's (a stale disk cache, or a kernel whose
    globals changed after it was compiled): plant state, controller state, commanded, held and
    delivered torque must agree to 1e-8 relative.  It cannot see a kernel whose effect on those first
    samples is below that (a smooth-start trajectory is almost at rest there).  Returns what differs,
    or None.
    """
    names = ("time", "plant state", "controller state", "commanded torque", "held input", "delivered torque")
    for name, want, got in zip(names, python[:6], out[:6], strict=True):
        k = want.shape[0]
        want, got = np.asarray(want), np.asarray(got)[:k]
        scale = float(np.max(np.abs(want))) if want.size else 0.0
        if want.size and not np.allclose(got, want, rtol=1e-8, atol=1e-12 * max(scale, 1e-300)):
            gap = float(np.max(np.abs(got - want)))
            return (f"the compiled {name} over the first samples differs from the Python engine's by {gap:.3g} "
                    "(a stale compiled cache, or a kernel that reads globals changed since it was compiled)")
    return None


def inertia_batch(model: KernelModel, q: np.ndarray) -> np.ndarray | None:
    """``M(q_k)`` for every row of ``q`` with the compiled kernel, if this process has compiled (or loaded)
    the loop for ``model``'s kernels; None otherwise (the caller evaluates per sample)."""
    for key in COMPILED_FROM:
        if key[0] is model.kernels:
            module, _where = _compile(*key)  # cached: the module already loaded
            return module.inertia_many(model.theta, np.ascontiguousarray(q, dtype=float))
    return None


def _pwm_arguments(act: Any) -> tuple[Any, Any, float, float]:
    """The PWM chain's parameters as the compiled loop takes them: conversion, motor, limit, rate."""
    cv, mo = act.conversion, act.motor
    conv = (cv.scale, cv.servos, np.array([cv.kt, cv.resistance, cv.supply]))
    motor = (np.asarray(mo.servos, float), np.array([mo.kt, mo.resistance, mo.supply, mo.effective_ke]))
    pwm_limit = act.saturation.limit if act.saturation.enabled else np.inf
    pwm_rate = act.rate_limiter.rate if act.rate_limiter.enabled else np.inf
    return conv, motor, float(pwm_limit), float(pwm_rate)


def controller_step_function(controller: Controller, actuation: Any = None) -> Any:
    """The controller's sample, compiled, as a Python callable: ``evaluate`` then ``advance`` through
    the same kernels as the loop.

    Without ``actuation`` (or with the ideal one) it is ``step(x, q, dq, qd, dqd, ddqd, h) -> (tau,
    x_next, bound_hits)``.  With the QArm's PWM chain (:class:`~adaptarm.actuators.chain.PWMActuation`,
    linear torque-to-PWM law) the chain follows in the same compiled call, ``step(x, q, dq, qd, dqd,
    ddqd, h, t, duty) -> (tau, x_next, bound_hits, duty_next, flags)`` with ``duty`` the rate limiter's
    state and ``flags`` (2, n) the saturation and rate-limit flags.

    For a real-time loop that calls the law from Python each sample (the object methods cost tens of
    microseconds of interpreter time).  Gains are read once, here: a controller changed afterwards
    needs a new step function.

    Raises
    ------
    ParameterError
        numba is missing, or the controller or the chain has no compiled kernel (the message says why).
    """
    from ..errors import ParameterError

    reason = "numba is not installed (pip install 'adaptarm[fast]')" if not HAVE_NUMBA else _controller_reason(controller)
    if reason:
        raise ParameterError("controller", f"cannot compile its step: {reason}")
    key = (controller.model.kernels, controller.model.kernels.regressor, controller.law_kernel, controller.advance_kernel)
    module, _where = _compile(*key)
    theta, params, n_bounded = controller.model.theta, controller.kernel_parameters(), controller.n_delta
    if actuation is None or type(actuation) is CH.IdealActuation:
        step = module.controller_step

        def run(x: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
                h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return step(theta, params, x, q, dq, qd, dqd, ddqd, float(h), n_bounded)

        return run
    chain_reason = supports(controller, SmoothSine([0.0] * controller.n_joints, 1.0, 1.0), actuation)
    if chain_reason or not isinstance(actuation, CH.PWMActuation):
        raise ParameterError("actuation", f"cannot compile its step: {chain_reason or type(actuation).__name__}")
    conv, _motor, pwm_limit, pwm_rate = _pwm_arguments(actuation)
    lam_of = actuation.effectiveness.delta
    pwm_step = module.controller_pwm_step

    def run_pwm(x: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
                h: float, t: float, duty: np.ndarray) -> tuple[np.ndarray, ...]:
        return pwm_step(theta, params, x, q, dq, qd, dqd, ddqd, float(h), n_bounded, 1.0 + lam_of(t), conv,
                        pwm_limit, pwm_rate, duty)

    return run_pwm
