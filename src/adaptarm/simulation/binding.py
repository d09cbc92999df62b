"""Binding a run's components to the names of the sampled-data loop (:mod:`.sampled_loop`).

:class:`LoopComponents` gathers, for one run, every component of the closed loop (plant, trajectory,
sensor, controller, effectiveness, actuation, joint limits), their initial states and, when asked,
their kernels and kernel parameters.  The Python engine binds the loop's names to the components'
methods (:func:`python_loop`); the compiled engine imports their kernels instead
(:mod:`.compiled`).  :func:`why_not_compiled` says which component, if any, has no compiled kernel.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from .._kernel import HAVE_NUMBA, into_form_of
from .._validation import FloatArray
from ..actuators.chain import Actuation
from ..actuators.effectiveness import Effectiveness
from ..errors import ParameterError, SimulationDiverged
from ..laws.controllers import AdaptiveController, Controller
from ..models.base import KernelModel
from ..trajectories.trajectories import Trajectory
from . import loop_data as D
from . import plant as PL

TEMPLATE = Path(__file__).with_name("sampled_loop.py")
PLACEHOLDER = ("inertia = coriolis = gravity = friction = bias = forward_dynamics_into = reference = measure = control = "
               "advance = effectiveness_delta = "
               "actuate = deliver = drive = limit = regressor = controller_law = controller_advance = reference_into = "
               "controller_law_into = controller_advance_into = effectiveness_delta_into = deliver_into = measure_into = "
               "limit_into = regressor_into = actuate_into = inertia_into = None  # @components: bound by the engine")

# Per role: the kernel attributes a kind provides, the methods that wrap one of them (a class may
# override such a method only where it also sets the kernel it wraps: there the two are the author's
# pair), and the methods the compiled loop never calls (any override keeps a run on Python).
KERNEL_ROLES: dict[str, tuple[dict[str, str], tuple[str, ...]]] = {
    "controller": ({"evaluate": "law_kernel", "advance": "advance_kernel"}, ()),
    "trajectory": ({"evaluate": "trajectory_kernel"}, ()),
    "effectiveness": ({"delta": "delta_kernel"}, ("diagonal", "apply")),
    "actuation": ({"sample_stages": "sample_kernel", "sample": "sample_kernel", "torque": "torque_kernel"}, ()),
    "sensor": ({"measure": "measure_kernel"}, ("quantise",)),
    "joint limits": ({"apply": "limits_kernel"}, ()),
}
# the base class of each role: where its fixed methods are defined
ROLE_BASES: dict[str, type] = {"controller": Controller, "trajectory": Trajectory, "effectiveness": Effectiveness,
                               "actuation": Actuation, "sensor": PL.Sensor, "joint limits": PL.JointLimits}


def template_source() -> str:
    text = TEMPLATE.read_text()
    if PLACEHOLDER not in text:  # pragma: no cover - guards edits of the template
        raise RuntimeError("the sampled-loop template lost its component placeholder line")
    return text


@dataclass(frozen=True)
class LoopComponents:
    """The components of one sampled-data run (``sensor`` and ``limits`` may be None: exact sensing,
    no joint limits)."""

    model: KernelModel
    controller: Controller
    trajectory: Trajectory
    actuation: Actuation
    sensor: PL.Sensor | None = None
    limits: PL.JointLimits | None = None

    @property
    def effectiveness(self) -> Effectiveness:
        return self.actuation.effectiveness

    def by_role(self) -> dict[str, Any]:
        return {"controller": self.controller, "trajectory": self.trajectory, "effectiveness": self.effectiveness,
                "actuation": self.actuation, "sensor": self.sensor, "joint limits": self.limits}

    def drive_states(self, q0: FloatArray, dq0: FloatArray) -> FloatArray:
        """The actuation's drivetrain states at ``t = 0`` (none for most)."""
        init = getattr(self.actuation, "drive_init", None)
        return np.zeros(0) if init is None else np.asarray(init(q0, dq0), dtype=float)

    def initial_states(self, q0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Controller, sensor and actuation states at ``t = 0``."""
        sense = self.sensor.init(q0) if self.sensor is not None else np.zeros(0)
        return (np.asarray(self.controller.init(), dtype=float), np.asarray(sense, dtype=float),
                np.asarray(self.actuation.init(), dtype=float))

    def kernels(self) -> dict[str, Any]:
        """The loop's names bound to the components' kernels (the compiled engine imports these)."""
        k = self.model.kernels
        return {
            "inertia": k.inertia, "coriolis": k.coriolis, "gravity": k.gravity, "friction": k.friction,
            "bias": k.bias, "forward_dynamics_into": k.forward_dynamics_into,
            "reference": self.trajectory.trajectory_kernel,
            "measure": self.sensor.measure_kernel if self.sensor is not None else PL.exact_measure,
            "regressor": self.controller.model.kernels.regressor, "controller_law": self.controller.law_kernel,
            "controller_advance": self.controller.advance_kernel,
            # the allocation-free forms, where the component gives one that matches its pure kernel
            "reference_into": into_form(self.trajectory.trajectory_kernel),
            "controller_law_into": into_form(self.controller.law_kernel),
            "controller_advance_into": into_form(self.controller.advance_kernel),
            "effectiveness_delta_into": into_form(self.effectiveness.delta_kernel),
            "deliver_into": into_form(self.actuation.torque_kernel),
            "measure_into": into_form(self.sensor.measure_kernel if self.sensor is not None else PL.exact_measure),
            "limit_into": into_form(self.limits.limits_kernel if self.limits is not None else PL.free_joints),
            "regressor_into": into_form(self.controller.model.kernels.regressor),
            "actuate_into": into_form(self.actuation.sample_kernel),
            "inertia_into": into_form(k.inertia),
            "effectiveness_delta": self.effectiveness.delta_kernel,
            "actuate": self.actuation.sample_kernel, "deliver": self.actuation.torque_kernel,
            "drive": getattr(self.actuation, "drive_kernel", None),  # None: the template's (deliver, no states)
            "limit": self.limits.limits_kernel if self.limits is not None else PL.free_joints,
        }

    def kernel_parameters(self) -> D.LoopParameters:
        """Each component's kernel parameters, as the loop takes them."""
        return D.LoopParameters(
            plant=self.model.theta, reference=self.trajectory.kernel_parameters(),
            measure=self.sensor.kernel_parameters() if self.sensor is not None else (0.0,),
            control=D.ControlParameters(self.controller.model.theta, self.controller.kernel_parameters()),
            effectiveness=self.effectiveness.kernel_parameters(), actuation=self.actuation.kernel_parameters(),
            limit=self.limits.kernel_parameters() if self.limits is not None else (0.0,),
        )

    def placeholder_parameters(self) -> D.LoopParameters:
        """The parameters the Python engine's loop takes: its methods read their own, the plant's
        kernels (called directly) read the model's ``theta``."""
        return D.LoopParameters(self.model.theta, *((0.0,),) * 6)

    def schedule(self, opts: Any) -> D.Schedule:
        """The run's :class:`~.loop_data.Schedule` from its options."""
        return D.Schedule(period=float(opts.period), substeps=int(opts.substeps), n_bounded=int(self.controller.n_delta),
                          n_samples=int(opts.n_samples), state_bound=float(opts.state_bound),
                          record_every=int(opts.record_every), record_inertia=records_inertia(self.controller),
                          controller_bound=np.ascontiguousarray(self.controller.state_bounds(opts.state_bound), dtype=float))

    def sizes(self, n_state: int) -> D.Sizes:
        return record_sizes(self.model.n_joints, self.controller, self.actuation, n_state)

    def methods(self) -> dict[str, Any]:
        """The loop's names bound to the components' Python methods (the Python engine)."""
        ctrl, traj, lam, act, sensor, limits = (self.controller, self.trajectory, self.effectiveness, self.actuation,
                                                self.sensor, self.limits)
        k = self.model.kernels
        out = {"inertia": k.inertia, "coriolis": k.coriolis, "gravity": k.gravity, "friction": k.friction, "bias": k.bias,
               "forward_dynamics_into": k.forward_dynamics_into,
               "reference": lambda params, t: traj.evaluate(t),
               "control": lambda params, x, t, q, dq, qd, dqd, ddqd: ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd),
               "advance": lambda params, x, dx, h, n_bounded: ctrl.advance(x, dx, h),
               "effectiveness_delta": lambda params, t: lam.delta(t),
               "actuate": _actuation_step(act),
               "deliver": lambda params, t, lam_t, held, dq: act.torque(t, held, dq),
               "drive": (None if getattr(act, "drive_kernel", None) is None else
                         (lambda params, t, lam_t, held, q, dq, w: act.drive(t, held, q, dq, w))),
               "measure": PL.exact_measure if sensor is None else (lambda params, state, q, dq, h: sensor.measure(state, q, dq, h)),
               "limit": PL.free_joints if limits is None else (lambda params, z: limits.apply(z)),
               # the Python engine calls the pure methods: no allocation-free kernel stands in for them
               "reference_into": None, "controller_law_into": None, "controller_advance_into": None,
               "effectiveness_delta_into": None, "deliver_into": None, "measure_into": None, "limit_into": None,
               "regressor_into": None, "actuate_into": None, "inertia_into": None}
        return out


def records_inertia(controller: Controller) -> bool:
    """Whether the loop records ``M(q_k)``: for an adaptive controller's Lyapunov function."""
    return isinstance(controller, AdaptiveController)


def record_sizes(n_joints: int, controller: Controller, actuation: Actuation, n_state: int) -> D.Sizes:
    """What the records' shapes depend on, for these components (a controller state of ``n_state``)."""
    return D.Sizes(int(n_joints), int(n_state), int(controller.n_delta), len(actuation.output_names),
                   len(actuation.stage_names), records_inertia(controller))


def _actuation_step(act: Actuation) -> Any:
    """The actuation's sample as the Python engine calls it: ``sample_stages``, or ``sample`` where a
    subclass (or the instance) replaced ``sample`` after the class that defines ``sample_stages``
    (its stage outputs are then unknown: NaN)."""
    cls = type(act)
    by_sample, by_stages = _owner(cls, "sample"), _owner(cls, "sample_stages")
    replaced = "sample" in vars(act) and "sample_stages" not in vars(act)
    if replaced or (by_sample is not None and by_stages is not None and by_sample is not by_stages
                    and issubclass(by_sample, by_stages)):
        n_out = len(act.output_names)

        def step(params: Any, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray, h: float) -> Any:
            held, state, flags = act.sample(state, t, tau, h)
            return held, state, np.full((n_out, np.shape(tau)[0]), np.nan), flags

        return step
    return lambda params, state, t, lam, tau, h: act.sample_stages(state, t, tau, h)


@lru_cache(maxsize=1)
def _python_code() -> Any:
    return compile(template_source().replace(PLACEHOLDER, "pass"), str(TEMPLATE), "exec")


def python_namespace(components: LoopComponents) -> dict[str, Any]:
    """The loop module executed as plain Python with its names bound to ``components``' methods."""
    namespace: dict[str, Any] = {"__name__": "adaptarm_sampled_loop_python", **components.methods()}
    exec(_python_code(), namespace)  # noqa: S102 - our own template, with our own bindings
    return namespace


def loop_arguments(components: LoopComponents, q0: np.ndarray, dq0: np.ndarray, opts: Any,
                   params: D.LoopParameters | None = None) -> LoopArguments:
    """The arguments of :func:`adaptarm.simulation.sampled_loop.loop` for one run (``params``: the
    components' kernel parameters; None: the Python engine's placeholders)."""
    x0, s0, a0 = components.initial_states(q0)
    state = D.LoopState(np.concatenate((q0, dq0, components.drive_states(q0, dq0))).astype(float),
                        np.asarray(x0, dtype=float).copy(), np.asarray(s0, dtype=float).copy(),
                        np.asarray(a0, dtype=float).copy())
    schedule = components.schedule(opts)
    return LoopArguments(params if params is not None else components.placeholder_parameters(), schedule, state,
                         components.sizes(state.x.shape[0]), state_names(components.controller))


@dataclass(frozen=True)
class LoopArguments:
    """What :func:`run_loop` passes to the loop: parameters, schedule and initial state, and the sizes
    of its records."""

    params: D.LoopParameters
    schedule: D.Schedule
    state: D.LoopState
    sizes: D.Sizes
    state_names: tuple[str, ...] = ()


def state_names(controller: Controller) -> tuple[str, ...]:
    """The name of each entry of the controller's state, as the result labels it (``phi_hat_p1``,
    ``delta_hat1``, ``delta_log_odds2``): what a divergence message names."""
    names: list[str] = []
    params = tuple(controller.model.parameter_names) if controller.n_phi else ()
    for group, size in controller.state_layout():
        for j in range(size):
            names.append(f"phi_hat_{params[j]}" if group == "phi_hat" and j < len(params) else f"{group}{j + 1}")
    return tuple(names)


recorded_samples = D.recorded_samples


CHUNK_SAMPLES = 8192  # samples per call of the loop: Ctrl-C and SIGTERM are handled between calls


def run_loop(loop: Any, args: LoopArguments, opts: Any) -> D.LoopOutput:
    """Run ``loop`` over the whole run in chunks of :data:`CHUNK_SAMPLES` samples (a signal handler runs
    between them, so an interrupt stops even a compiled run within a chunk); raise
    :class:`SimulationDiverged` if it stopped early."""
    schedule = args.schedule
    n_samples = schedule.n_samples
    ks = D.recorded_samples(n_samples, schedule.record_every)
    records = D.allocate_records(args.sizes, ks.shape[0])
    tallies = D.allocate_tallies(args.sizes)
    state = D.LoopState(*(a.copy() for a in args.state))
    for first in range(0, n_samples + 1, CHUNK_SAMPLES):
        last = min(first + CHUNK_SAMPLES - 1, n_samples)
        bad_k, signal, index, value = loop(args.params, schedule, state, records, tallies, first, last)
        if bad_k >= 0:  # the torque has no bound, only finiteness
            name = args.state_names[index] if signal == "controller state" else f"{signal}{index + 1}"
            bound = (np.inf if signal == "tau" else float(schedule.controller_bound[index])
                     if signal == "controller state" and index < schedule.controller_bound.shape[0] else schedule.state_bound)
            raise SimulationDiverged(bad_k * schedule.period, name, float(value), bound)
    return D.LoopOutput(ks * schedule.period, records,
                        LoopTallies(*tallies, n_samples=n_samples, period=schedule.period))


@dataclass(frozen=True)
class LoopTallies:
    """What the loop accumulated at every sample (:class:`~.loop_data.Tallies`), with the run's length."""

    sums: np.ndarray
    counts: np.ndarray
    hits: np.ndarray
    n_samples: int
    period: float


def loop_functions(components: LoopComponents, engine: str = "auto") -> tuple[Any, D.LoopParameters, str]:
    """The loop module's functions for ``components`` (``sample_period``, ``integrate_period``,
    ``measure``, ``limit``, ...), the parameters they take and the engine that runs them: compiled
    unless ``engine`` is ``"python"`` or a component has no kernel (the hardware runner and the sim
    backend call the same two halves of a period as the offline loop)."""
    if engine != "python" and why_not_compiled(components) is None:
        from . import compiled

        module, _where = compiled.loop_module(components)
        return module, components.kernel_parameters(), "compiled"
    return SimpleNamespace(**python_namespace(components)), components.placeholder_parameters(), "python"


def first_call(fn_holder: Any, name: str, components: LoopComponents, *args: Any) -> None:
    """Before the first call of ``fn_holder.name`` (from :func:`loop_functions`) with ``args``: on the
    compiled engine, compile it, interruptibly, and say so (:func:`.compiled.first_call`); on Python,
    nothing."""
    if isinstance(fn_holder, SimpleNamespace):
        return
    from . import compiled

    compiled.first_call(fn_holder, name, components, *args)


def check_shapes(components: LoopComponents, q0: np.ndarray, dq0: np.ndarray, opts: Any) -> None:
    """Refuse components whose outputs at the first sample have the wrong shape, naming the component,
    the output and both shapes.

    NumPy (and numba) would broadcast a 1-entry torque onto every joint, or a 1-entry derivative onto
    every estimate, and run without a word.  Each of the loop's component functions is called once at
    ``t = 0`` through the Python engine's bindings (the methods that wrap the kernels), so the check
    holds for both engines; the compiled engine's first-samples guard then holds its kernels to the same
    values.
    """
    ns = python_namespace(components)
    p = components.placeholder_parameters()
    ctrl, act = components.controller, components.actuation
    n, h = components.model.n_joints, float(opts.period)
    x0, s0, a0 = components.initial_states(q0)
    w0 = components.drive_states(q0, dq0)
    names = {"controller": f"{type(ctrl).__name__} ({ctrl.name!r})", "trajectory": type(components.trajectory).__name__,
             "effectiveness": type(components.effectiveness).__name__, "actuation": type(act).__name__,
             "sensor": type(components.sensor).__name__, "limits": type(components.limits).__name__}

    def want(role: str, what: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != shape:
            raise ParameterError(role, f"{names[role]} gives {what} of shape {arr.shape}, expected {shape} "
                                       f"(the model has {n} joints)")
        return arr

    q_m, dq_m, s1 = ns["measure"](p.measure, s0.copy(), q0.copy(), dq0.copy(), h)
    want("sensor", "the measured angle", q_m, (n,))
    want("sensor", "the measured speed", dq_m, (n,))
    want("sensor", "the next state", s1, s0.shape)
    qd, dqd, ddqd = ns["reference"](p.reference, 0.0)
    for what, value in (("qd", qd), ("dqd", dqd), ("ddqd", ddqd)):
        want("trajectory", what, value, (n,))
    tau, dx = ns["control"](p.control, x0.copy(), 0.0, q_m, dq_m, qd, dqd, ddqd)
    tau = want("controller", "the torque (evaluate)", tau, (n,))
    want("controller", "the state derivative (evaluate)", dx, x0.shape)
    x1, hits = ns["advance"](p.control, x0.copy(), np.asarray(dx, float), h, int(ctrl.n_delta))
    want("controller", "the next state (advance)", x1, x0.shape)
    want("controller", "the bound enforcements (advance)", hits, (int(ctrl.n_delta),))
    d = want("effectiveness", "delta(t)", ns["effectiveness_delta"](p.effectiveness, 0.0), (n,))
    held, a1, outputs, flags = ns["actuate"](p.actuation, a0.copy(), 0.0, 1.0 + d, tau, h)
    held = want("actuation", "the held input", held, (n,))
    want("actuation", "the next state", a1, a0.shape)
    want("actuation", "the stage outputs (one row per output name)", outputs, (len(act.output_names), n))
    want("actuation", "the stage flags (one row per stage name)", flags, (len(act.stage_names), n))
    torque, dw = ns["drive"](p.actuation, 0.0, 1.0 + d, held, q0.copy(), dq0.copy(), w0.copy())
    want("actuation", "the delivered torque", torque, (n,))
    want("actuation", "the drivetrain states' derivative", dw, w0.shape)
    z, on = ns["limit"](p.limit, np.concatenate((q0, dq0)))
    want("limits", "the limited (q, dq)", z, (2 * n,))
    want("limits", "the stop flags", on, (n,))


# -- can it be compiled? ---------------------------------------------------------------------------


def _owner(cls: type, attr: str) -> type | None:
    """The nearest class in ``cls``'s MRO whose own namespace defines ``attr`` (None: none does)."""
    return next((c for c in cls.__mro__ if attr in vars(c)), None)


def replaced_method(obj: Any, role: str) -> str | None:
    """The first method of ``obj`` that its kernels do not implement, else None.

    A wrapper method (``evaluate`` around ``law_kernel``) is implemented by the kernel if the class that
    defines the method is the class that sets that kernel, or one of its bases: a subclass that
    overrides ``advance`` while inheriting ``advance_kernel`` is not (compiling it would run the
    parent's update without a word).  A fixed method (``Effectiveness.diagonal``) must be the role
    base's own.  A method set on the instance is never implemented by a kernel.
    """
    wrappers, fixed = KERNEL_ROLES[role]
    own = vars(obj) if hasattr(obj, "__dict__") else {}
    cls = type(obj)
    for name in (*wrappers, *fixed):
        if name in own:
            return f"{cls.__name__}.{name} (set on the instance)"
    for name, attr in wrappers.items():
        method_owner, kernel_owner = _owner(cls, name), _owner(cls, attr)
        if method_owner is None or kernel_owner is None:
            continue
        if method_owner is not kernel_owner and issubclass(method_owner, kernel_owner):
            return f"{cls.__name__}.{name}"
    base = ROLE_BASES.get(role)
    for name in fixed:
        if base is not None and getattr(cls, name, None) is not getattr(base, name, None):
            return f"{cls.__name__}.{name}"
    return None


def into_form(fn: Any) -> Any:
    """The allocation-free form declared for the kernel ``fn`` (:func:`adaptarm._kernel.with_into_form`),
    if it can be imported by name; else None (the loop then calls ``fn`` and copies its result).  Keyed by
    the very function a component names, so a component that replaces a kernel never gets its parent's."""
    into = into_form_of(fn)
    return into if into is not None and import_line(into, "into") is not None else None


def import_line(fn: Any, alias: str) -> str | None:
    """``from module import name as alias`` if ``fn`` is importable by its name, else None (the
    compiled engine imports kernels so; numba caches only what it can import)."""
    import sys

    if fn is None:  # an optional kernel the component does not give: the template's default stands in
        return f"{alias} = None"
    module = sys.modules.get(getattr(fn, "__module__", "") or "")
    name = getattr(fn, "__qualname__", "")
    if module is None or "." in name or "<" in name or getattr(module, name, None) is not fn:
        return None
    return f"from {module.__name__} import {name} as {alias}"


def component_reason(role: str, obj: Any) -> str | None:
    """Why the component ``obj`` in ``role`` cannot run compiled, or None."""
    wrappers, _fixed = KERNEL_ROLES[role]
    attrs = tuple(dict.fromkeys(wrappers.values()))
    name = type(obj).__name__
    label = f"{role} {name}" + (f" ({obj.name!r})" if role == "controller" else "")
    missing = [a for a in attrs if getattr(obj, a, None) is None]
    if missing:
        return f"{label} has no compiled kernel ({', '.join(missing)} not set)"
    hit = replaced_method(obj, role)
    if hit:
        return f"{role} {hit} overrides a kernel-based method without a compiled kernel of its own"
    for a in attrs:
        if import_line(getattr(obj, a), a) is None:
            return f"{role} {name}.{a} is not a module-level function (numba cannot cache it)"
    optional = getattr(obj, "drive_kernel", None) if role == "actuation" else None  # drivetrain states
    if optional is not None and import_line(optional, "drive_kernel") is None:
        return f"{role} {name}.drive_kernel is not a module-level function (numba cannot cache it)"
    try:
        obj.kernel_parameters()
    except NotImplementedError as exc:
        return f"{role} {name}: {exc}"
    return None


def why_not_compiled(components: LoopComponents) -> str | None:
    """None if the compiled engine runs exactly these components, else which one keeps the run on Python.

    Every component must provide its kernels, with none of the methods that call them replaced.
    (The plant's kernels are tried when the loop compiles: a kernel outside numba's subset is
    reported then.)
    """
    if not HAVE_NUMBA:
        return "numba is not installed (pip install 'adaptarm[fast]')"
    for role, obj in components.by_role().items():
        if obj is None:
            continue
        reason = component_reason(role, obj)
        if reason:
            return reason
    return None
