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
from ..laws.controllers import Controller
from ..models.base import KernelModel
from ..trajectories.trajectories import Trajectory
from . import plant as PL

SIGNALS = ("tau", "q", "dq", "controller state")  # the loop's divergence codes
TEMPLATE = Path(__file__).with_name("sampled_loop.py")
PLACEHOLDER = ("inertia = coriolis = gravity = friction = reference = measure = control = advance = effectiveness_delta = "
               "actuate = deliver = limit = regressor = controller_law = controller_advance = None  # @components: bound "
               "by the engine")

# role, the kernel attributes a kind provides, and the methods that must not replace them
KERNEL_ROLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "controller": (("law_kernel", "advance_kernel"), ("evaluate", "advance")),
    "trajectory": (("trajectory_kernel",), ("evaluate",)),
    "effectiveness": (("delta_kernel",), ("delta", "diagonal", "apply")),
    "actuation": (("sample_kernel", "torque_kernel"), ("sample", "sample_stages", "torque")),
    "sensor": (("measure_kernel",), ("measure", "quantise")),
    "joint limits": (("limits_kernel",), ("apply",)),
}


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
            "reference": self.trajectory.trajectory_kernel,
            "measure": self.sensor.measure_kernel if self.sensor is not None else PL.exact_measure,
            "regressor": self.controller.model.kernels.regressor, "controller_law": self.controller.law_kernel,
            "controller_advance": self.controller.advance_kernel,
            "effectiveness_delta": self.effectiveness.delta_kernel,
            "actuate": self.actuation.sample_kernel, "deliver": self.actuation.torque_kernel,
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
        out = {"inertia": k.inertia, "coriolis": k.coriolis, "gravity": k.gravity, "friction": k.friction,
               "reference": lambda params, t: traj.evaluate(t),
               "control": lambda params, x, t, q, dq, qd, dqd, ddqd: ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd),
               "advance": lambda params, x, dx, h, n_bounded: ctrl.advance(x, dx, h),
               "effectiveness_delta": lambda params, t: lam.delta(t),
               "actuate": lambda params, state, t, lam_t, tau, h: act.sample_stages(state, t, tau, h),
               "deliver": lambda params, t, lam_t, held, dq: act.torque(t, held, dq),
               "measure": PL.exact_measure if sensor is None else (lambda params, state, q, dq, h: sensor.measure(state, q, dq, h)),
               "limit": PL.free_joints if limits is None else (lambda params, z: limits.apply(z))}
        return out


@lru_cache(maxsize=1)
def _python_code() -> Any:
    return compile(template_source().replace(PLACEHOLDER, "pass"), str(TEMPLATE), "exec")


def python_namespace(components: LoopComponents) -> dict[str, Any]:
    """The loop module executed as plain Python with its names bound to ``components``' methods."""
    namespace: dict[str, Any] = {"__name__": "adaptarm_sampled_loop_python", **components.methods()}
    exec(_python_code(), namespace)  # noqa: S102 - our own template, with our own bindings
    return namespace


def loop_arguments(components: LoopComponents, q0: np.ndarray, dq0: np.ndarray, opts: Any,
                   params: dict[str, Any] | None = None) -> tuple[Any, ...]:
    """The arguments of :func:`adaptarm.simulation.sampled_loop.loop` for one run (``params``: the
    components' kernel parameters; placeholders for the Python engine, whose methods read their own)."""
    x0, s0, a0 = components.initial_states(q0)
    # the Python engine's methods read their own parameters; the plant's kernels are called directly
    p = params or {"plant": components.model.theta, **{name: (0.0,) for name in (
        "reference", "measure", "control", "effectiveness", "actuation", "limit")}}
    ctrl, act = components.controller, components.actuation
    return (p["plant"], np.concatenate((q0, dq0)), p["reference"], p["measure"], s0, p["control"], x0,
            int(ctrl.n_delta), p["effectiveness"], p["actuation"], a0, len(act.output_names), len(act.stage_names),
            p["limit"], int(opts.n_samples), float(opts.period), int(opts.substeps), float(opts.state_bound))


def run_loop(loop: Any, args: tuple[Any, ...], opts: Any) -> tuple[np.ndarray, ...]:
    """Call ``loop`` and raise :class:`SimulationDiverged` if it stopped early; returns ``t`` and the records."""
    records, bad_k, code, peak = loop(*args)
    t = np.arange(opts.n_samples + 1) * opts.period
    if bad_k >= 0:
        raise SimulationDiverged(float(t[bad_k]), SIGNALS[code], float(peak), opts.state_bound)
    return (t, *records)


# -- can it be compiled? ---------------------------------------------------------------------------


def _kernel_owner(obj: Any, attrs: tuple[str, ...]) -> type | None:
    """The nearest class of ``obj`` that sets one of the kernel attributes ``attrs`` (None: none does)."""
    for cls in type(obj).__mro__:
        if any(vars(cls).get(a) is not None for a in attrs if a in vars(cls)):
            return cls
    return None


def replaced_method(obj: Any, attrs: tuple[str, ...], methods: tuple[str, ...]) -> str | None:
    """The first of ``methods`` that ``obj`` replaces after the class that set its kernels (in a
    subclass, or on the instance), else None.

    A subclass that overrides a method without setting a kernel of its own has no compiled kernel
    for it; compiling the parent's kernel instead would run the parent's law without a word.
    """
    own = vars(obj) if hasattr(obj, "__dict__") else {}
    for name in methods:
        if name in own:
            return f"{type(obj).__name__}.{name} (set on the instance)"
    owner = _kernel_owner(obj, attrs)
    if owner is None:
        return None
    for name in methods:
        if getattr(type(obj), name, None) is not getattr(owner, name, None):
            return f"{type(obj).__name__}.{name}"
    return None


def _importable(fn: Any) -> bool:
    import sys

    module = sys.modules.get(getattr(fn, "__module__", "") or "")
    name = getattr(fn, "__qualname__", "")
    return module is not None and "." not in name and "<" not in name and getattr(module, name, None) is fn


def component_reason(role: str, obj: Any) -> str | None:
    """Why the component ``obj`` in ``role`` cannot run compiled, or None."""
    attrs, methods = KERNEL_ROLES[role]
    name = type(obj).__name__
    label = f"{role} {name}" + (f" ({obj.name!r})" if role == "controller" else "")
    missing = [a for a in attrs if getattr(obj, a, None) is None]
    if missing:
        return f"{label} has no compiled kernel ({', '.join(missing)} not set)"
    hit = replaced_method(obj, attrs, methods)
    if hit:
        return f"{role} {hit} overrides the kernel-based method without a compiled kernel"
    for a in attrs:
        if not _importable(getattr(obj, a)):
            return f"{role} {name}.{a} is not a module-level function (numba cannot cache it)"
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
