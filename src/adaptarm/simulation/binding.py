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
from typing import Any

import numpy as np

from .._kernel import HAVE_NUMBA
from .._validation import FloatArray
from ..actuators.chain import Actuation
from ..actuators.effectiveness import Effectiveness
from ..errors import SimulationDiverged
from ..laws.controllers import AdaptiveController, Controller
from ..models.base import KernelModel
from ..trajectories.trajectories import Trajectory
from . import plant as PL

SIGNALS = ("tau", "q", "dq", "controller state")  # the loop's divergence codes (entries numbered from 1)
TEMPLATE = Path(__file__).with_name("sampled_loop.py")
PLACEHOLDER = ("inertia = coriolis = gravity = friction = bias = forward_dynamics_into = reference = measure = control = "
               "advance = effectiveness_delta = "
               "actuate = deliver = drive = limit = regressor = controller_law = controller_advance = None  # @components: "
               "bound by the engine")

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
            "effectiveness_delta": self.effectiveness.delta_kernel,
            "actuate": self.actuation.sample_kernel, "deliver": self.actuation.torque_kernel,
            "drive": getattr(self.actuation, "drive_kernel", None),  # None: the template's (deliver, no states)
            "limit": self.limits.limits_kernel if self.limits is not None else PL.free_joints,
        }

    def kernel_parameters(self) -> dict[str, Any]:
        """Each component's kernel parameters, as the loop takes them."""
        return {
            "plant": self.model.theta, "reference": self.trajectory.kernel_parameters(),
            "measure": self.sensor.kernel_parameters() if self.sensor is not None else (0.0,),
            "control": (self.controller.model.theta, self.controller.kernel_parameters()),
            "effectiveness": self.effectiveness.kernel_parameters(), "actuation": self.actuation.kernel_parameters(),
            "limit": self.limits.kernel_parameters() if self.limits is not None else (0.0,),
        }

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
               "limit": PL.free_joints if limits is None else (lambda params, z: limits.apply(z))}
        return out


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
                   params: dict[str, Any] | None = None) -> LoopArguments:
    """The arguments of :func:`adaptarm.simulation.sampled_loop.loop` for one run (``params``: the
    components' kernel parameters; placeholders for the Python engine, whose methods read their own)."""
    x0, s0, a0 = components.initial_states(q0)
    # the Python engine's methods read their own parameters; the plant's kernels are called directly
    p = params or {"plant": components.model.theta, **{name: (0.0,) for name in (
        "reference", "measure", "control", "effectiveness", "actuation", "limit")}}
    ctrl, act = components.controller, components.actuation
    fixed = (p["plant"], p["reference"], p["measure"], p["control"], int(ctrl.n_delta), p["effectiveness"],
             p["actuation"], p["limit"], int(opts.n_samples), float(opts.period), int(opts.substeps),
             float(opts.state_bound), isinstance(ctrl, AdaptiveController), int(opts.record_every))
    state = (np.concatenate((q0, dq0, components.drive_states(q0, dq0))).astype(float), np.asarray(x0, dtype=float).copy(),
             np.asarray(s0, dtype=float).copy(), np.asarray(a0, dtype=float).copy())
    return LoopArguments(fixed, state, len(act.output_names), len(act.stage_names), state_names(ctrl),
                         int(np.shape(q0)[0]))


@dataclass(frozen=True)
class LoopArguments:
    """What :func:`run_loop` passes to the loop: the run's fixed arguments and its initial state."""

    fixed: tuple[Any, ...]
    state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    n_outputs: int
    n_flags: int
    state_names: tuple[str, ...] = ()
    n_joints: int = 0  # state[0] = (q, dq, drivetrain states): its length is 2 n only without the latter


def state_names(controller: Controller) -> tuple[str, ...]:
    """The name of each entry of the controller's state, as the result labels it (``phi_hat_p1``,
    ``delta_hat1``, ``delta_log_odds2``): what a divergence message names."""
    names: list[str] = []
    params = tuple(controller.model.parameter_names) if controller.n_phi else ()
    for group, size in controller.state_layout():
        for j in range(size):
            names.append(f"phi_hat_{params[j]}" if group == "phi_hat" and j < len(params) else f"{group}{j + 1}")
    return tuple(names)


def recorded_samples(n_samples: int, every: int) -> np.ndarray:
    """The sample indices a run records: every ``every``-th and the last."""
    ks = np.arange(0, n_samples + 1, every)
    return ks if ks[-1] == n_samples else np.append(ks, n_samples)


def record_bytes(n_joints: int, n_state: int, n_bounded: int, n_outputs: int, n_flags: int, rows: int,
                 record_inertia: bool) -> int:
    """Bytes the loop's records take for ``rows`` recorded samples."""
    n = n_joints
    per_row = 2 * n + n_state + 2 * n + 4 * n + (n * n if record_inertia else 0) + (n_outputs + n_flags + 1) * n + n_bounded + 5 * n + (n_flags + 1) * n + n_bounded
    return 8 * per_row * rows


CHUNK_SAMPLES = 8192  # samples per call of the loop: Ctrl-C and SIGTERM are handled between calls


def run_loop(loop: Any, args: LoopArguments, opts: Any) -> tuple[Any, ...]:
    """Run ``loop`` over the whole run in chunks of :data:`CHUNK_SAMPLES` samples (a signal handler runs
    between them, so an interrupt stops even a compiled run within a chunk); raise
    :class:`SimulationDiverged` if it stopped early.  Returns ``t``, the records and the tallies."""
    z0, x0, _, _ = args.state
    n, n_samples, every = args.n_joints or z0.shape[0] // 2, int(opts.n_samples), int(opts.record_every)
    n_bounded, record_inertia = args.fixed[4], args.fixed[12]
    ks = recorded_samples(n_samples, every)
    rows = ks.shape[0]
    records = (np.zeros((rows, 2 * n)), np.zeros((rows, x0.shape[0])), np.zeros((rows, 2, n)), np.zeros((rows, n)),
               np.zeros((rows, n)), np.zeros((rows, n)), np.zeros((rows, n)),
               np.zeros((rows if record_inertia else 0, n, n)), np.zeros((rows, args.n_outputs, n)),
               np.zeros((rows, args.n_flags, n)), np.zeros((rows, n)), np.zeros((rows, n_bounded)), np.zeros((rows, 5, n)),
               np.zeros((rows, args.n_flags + 1, n)), np.zeros((rows, n_bounded)))
    tallies = (np.zeros((7, n)), np.zeros((args.n_flags + 1, n)), np.zeros(n_bounded))
    state = tuple(a.copy() for a in args.state)
    for first in range(0, n_samples + 1, CHUNK_SAMPLES):
        last = min(first + CHUNK_SAMPLES - 1, n_samples)
        bad_k, code, index, value = loop(*args.fixed, first, last, state, records, tallies)
        if bad_k >= 0:  # the torque has no bound, only finiteness
            name = args.state_names[index] if code == 3 else f"{SIGNALS[code]}{index + 1}"
            raise SimulationDiverged(bad_k * opts.period, name, float(value), np.inf if code == 0 else opts.state_bound)
    return (ks * opts.period, *records, LoopTallies(*tallies, n_samples=n_samples, period=float(opts.period)))


@dataclass(frozen=True)
class LoopTallies:
    """What the loop accumulated at every sample (see :func:`~adaptarm.simulation.sampled_loop.loop`)."""

    sums: np.ndarray
    counts: np.ndarray
    hits: np.ndarray
    n_samples: int
    period: float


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
