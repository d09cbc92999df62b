"""The data of the sampled-data loop (:mod:`.sampled_loop`), declared once, by name.

The loop takes five named structures, each a :class:`typing.NamedTuple` (numba compiles them and
caches the loop that takes them, so both engines pass the same objects):

* :class:`LoopParameters`: each component's kernel parameters, one field per role;
* :class:`Schedule`: the period, its sub-steps, the controller's bounded entries, the run's length,
  its state bound and what it records;
* :class:`LoopState`: the plant, controller, sensor and actuation states, updated in place;
* :class:`Records <Records>`: one array per recorded signal, one row per recorded sample, declared
  in :data:`RECORDS` (name, shape, meaning): allocation (:func:`allocate_records`), the memory
  estimate (:func:`record_bytes`), the result's assembly and the compiled engine's first-samples
  guard all read that table;
* :class:`Tallies`: what accumulates at every sample whatever is recorded (integrals, peaks, counts).

One sample's work is split in two halves that the offline loop, the hardware runner and the sim
backend all call (:func:`~adaptarm.simulation.sampled_loop.sample_period` and
:func:`~adaptarm.simulation.sampled_loop.integrate_period`); the first returns a :class:`Sample`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np


class ControlParameters(NamedTuple):
    """What a kernel controller's law reads: its own model's parameters (for its regressor) and its
    gains (:meth:`~adaptarm.laws.controllers.Controller.kernel_parameters`)."""

    theta: Any
    gains: Any


class LoopParameters(NamedTuple):
    """Each component's kernel parameters (placeholders on the Python engine, whose methods read their
    own; the plant's ``theta`` is always real: its kernels are called directly)."""

    plant: Any
    reference: Any
    measure: Any
    control: Any
    effectiveness: Any
    actuation: Any
    limit: Any


class Schedule(NamedTuple):
    """The period and what a run does with it.  The two halves of a sample read only ``period``,
    ``substeps`` and ``n_bounded``; the loop reads the rest (a real-time loop needs
    :meth:`of_period` only)."""

    period: float
    substeps: int
    n_bounded: int
    n_samples: int = 0
    state_bound: float = np.inf
    record_every: int = 1
    record_inertia: bool = False
    # per controller-state entry, its bound (inf: a coordinate, checked for finiteness only); empty: state_bound
    controller_bound: np.ndarray = np.zeros(0)

    @classmethod
    def of_period(cls, period: float, substeps: int, n_bounded: int) -> Schedule:
        return cls(float(period), int(substeps), int(n_bounded))


class LoopState(NamedTuple):
    """``z = (q, dq, w)`` (``w``: an actuation's drivetrain states), the controller's ``x``, the
    sensor's ``s`` and the actuation's ``a``."""

    z: np.ndarray
    x: np.ndarray
    s: np.ndarray
    a: np.ndarray


class Sample(NamedTuple):
    """What the sampling half computes at ``t_k``: the commanded torque, ``delta(t_k)``, the input the
    actuation holds over the period, its next state, its stage outputs and flags (one row per name),
    the controller's next state and its bound enforcements."""

    tau: np.ndarray
    delta: np.ndarray
    held: np.ndarray
    a: np.ndarray
    outputs: np.ndarray
    flags: np.ndarray
    x: np.ndarray
    hits: np.ndarray


class Workspace(NamedTuple):
    """The arrays one period's work writes into, allocated once per run (or per call of the loop) by
    the template's ``workspace``, so that a sample of the compiled loop allocates nothing for them:
    the commanded torque, the controller's derivative and next state, its bound enforcements, the
    errors ``(e, de)`` the law reads, ``delta(t_k)`` and ``Lambda(t_k)``, the joint torque at ``t_k``, the
    reference ``(qd, dqd, ddqd)``, the measured ``(q, dq)``, the regressor ``Yd``, the integrator's five
    stages, delta, ``Lambda``, the joint torque and the stop flags at an integrator stage (rows of
    ``stage``), and the joints' stop flags over the period; the actuation's held input, its next state, its
    stage outputs and its flags (one row per name)."""

    tau: np.ndarray
    dx: np.ndarray
    x_next: np.ndarray
    hits: np.ndarray
    errors: np.ndarray
    delta: np.ndarray
    lam: np.ndarray
    applied: np.ndarray
    reference: np.ndarray
    measured: np.ndarray
    regressor: np.ndarray
    stages: np.ndarray
    stage: np.ndarray
    on_stop: np.ndarray
    held: np.ndarray
    a_next: np.ndarray
    outputs: np.ndarray
    flags: np.ndarray


class Sizes(NamedTuple):
    """What the records' shapes depend on."""

    n_joints: int
    n_state: int
    n_bounded: int
    n_outputs: int
    n_flags: int
    record_inertia: bool


@dataclass(frozen=True)
class Record:
    """One recorded signal: its name (the field of :class:`Records`), its shape per recorded sample,
    what it holds, and the label under which the compiled engine's first samples are compared with the
    Python engine's (None: not compared)."""

    name: str
    shape: Callable[[Sizes], tuple[int, ...]]
    meaning: str
    guarded: str | None = None
    only_if: str | None = None  # a field of Sizes: recorded only when it is true (else no rows)

    def rows(self, sizes: Sizes, rows: int) -> int:
        return rows if self.only_if is None or getattr(sizes, self.only_if) else 0


# sums rows: the running integrals and peaks (the first five are also recorded, as ``running``)
SUM_ROWS = ("ise", "ist", "ist_applied", "max_abs_error", "error_norm_integral", "previous_e2", "previous_norm")
RECORDED_SUMS = 5

RECORDS: tuple[Record, ...] = (
    Record("z", lambda s: (2 * s.n_joints,), "the plant's (q, dq) at t_k", "plant state"),
    Record("x", lambda s: (s.n_state,), "the controller's state at t_k", "controller state"),
    Record("reference", lambda s: (2, s.n_joints), "(qd, dqd) at t_k"),
    Record("tau", lambda s: (s.n_joints,), "the commanded torque", "commanded torque"),
    Record("delta", lambda s: (s.n_joints,), "delta(t_k), Lambda = I + delta", "effectiveness"),
    Record("held", lambda s: (s.n_joints,), "the input the actuation holds over the period", "held input"),
    Record("delivered", lambda s: (s.n_joints,), "the joint torque at t_k", "delivered torque"),
    Record("inertia", lambda s: (s.n_joints, s.n_joints), "M(q_k), for an adaptive controller's Lyapunov function",
           only_if="record_inertia"),
    Record("outputs", lambda s: (s.n_outputs, s.n_joints), "the actuation's stage outputs, one row per name",
           "stage outputs"),
    Record("flags", lambda s: (s.n_flags, s.n_joints), "the actuation's stage flags, one row per name"),
    Record("joint_stops", lambda s: (s.n_joints,), "1 where a joint was on a stop over the previous period"),
    Record("bound_hits", lambda s: (s.n_bounded,), "the controller's bound enforcements at the previous update"),
    Record("running", lambda s: (RECORDED_SUMS, s.n_joints), "the first SUM_ROWS over [0, t_k]"),
    Record("running_counts", lambda s: (s.n_flags + 1, s.n_joints), "stage flags (and joint stops) counted over [0, t_k]"),
    Record("running_hits", lambda s: (s.n_bounded,), "bound enforcements counted over [0, t_k]"),
)

# the loop's records, one field per entry of RECORDS (a NamedTuple, so the compiled loop reads them by name)
Records = NamedTuple("Records", [(r.name, np.ndarray) for r in RECORDS])  # type: ignore[misc]


class Tallies(NamedTuple):
    """Accumulated at every sample: ``sums`` (rows :data:`SUM_ROWS`), ``counts`` (per stage flag, and
    joint stops last) and ``hits`` (bound enforcements)."""

    sums: np.ndarray
    counts: np.ndarray
    hits: np.ndarray


def allocate_records(sizes: Sizes, rows: int) -> Records:
    """Zeroed records for ``rows`` recorded samples."""
    return Records(*(np.zeros((r.rows(sizes, rows), *r.shape(sizes))) for r in RECORDS))


def record_bytes(sizes: Sizes, rows: int) -> int:
    """Bytes the loop's records take for ``rows`` recorded samples."""
    return sum(8 * r.rows(sizes, rows) * int(np.prod(r.shape(sizes))) for r in RECORDS)


def allocate_tallies(sizes: Sizes) -> Tallies:
    return Tallies(np.zeros((len(SUM_ROWS), sizes.n_joints)), np.zeros((sizes.n_flags + 1, sizes.n_joints)),
                   np.zeros(sizes.n_bounded))


def recorded_samples(n_samples: int, every: int) -> np.ndarray:
    """The sample indices a run records: every ``every``-th and the last (the loop's ``record_row``)."""
    ks = np.arange(0, n_samples + 1, every)
    return ks if ks[-1] == n_samples else np.append(ks, n_samples)


def recorded_rows(n_samples: int, every: int) -> int:
    """How many samples a run records (the length of :func:`recorded_samples`)."""
    return n_samples // every + 1 + (1 if n_samples % every else 0)


@dataclass(frozen=True)
class LoopOutput:
    """What a sampled run leaves: the recorded times, the records and the tallies."""

    t: np.ndarray
    records: Any  # Records
    tallies: Any  # binding.LoopTallies
