"""The safety supervisor between controller and backend.

Every cycle it checks the reading (non-finite values, joint-position limits with a margin, speed,
temperature, hardware-error bits, frozen readings while driving) and the command (non-finite, above
the PWM cap), and the runner's timing (consecutive missed deadlines).  The first rule that fails
trips it: the runner then writes zero PWM in the same cycle, stops the backend and ends the run; the
trip says which rule, which joint, when and with what value.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray
from .backends import Reading
from .config import SupervisorConfig


@dataclass(frozen=True)
class Trip:
    """Why the supervisor stopped the run."""

    rule: str
    joint: int | None  # 1-based, None when not joint-specific
    time: float
    value: float
    detail: str

    def __str__(self) -> str:
        where = f" on joint {self.joint}" if self.joint is not None else ""
        return f"{self.rule}{where} at t = {self.time:.4f} s (value {self.value:.6g}): {self.detail}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (a value that is not a number, as for a signal, is null)."""
        out = asdict(self)
        out["value"] = self.value if np.isfinite(self.value) else None
        return out


STILL_RAD = 3 * 2.0 * np.pi / 4096  # three encoder counts


class Supervisor:
    def __init__(self, config: SupervisorConfig, n_joints: int, period: float = 0.002) -> None:
        if len(config.joint_lower_deg) != n_joints:
            from ..errors import ParameterError

            raise ParameterError("supervisor.joint_lower_deg", f"needs {n_joints} entries, got {len(config.joint_lower_deg)}")
        self.config = config
        margin = np.radians(config.position_margin_deg)
        self.lower = np.radians(config.joint_lower_deg) + margin
        self.upper = np.radians(config.joint_upper_deg) - margin
        self.n = n_joints
        self.period = float(period)
        self._last: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._same = np.zeros(n_joints, dtype=int)  # cycles with the same angle while driving, per joint
        self._same_all = np.zeros(n_joints, dtype=int)  # ... the same angle, speed and current
        self._moved = np.zeros(n_joints)  # what the speed channel says the joint moved meanwhile [rad]
        self._missed_in_row = 0
        self.trip: Trip | None = None
        # consecutive missed deadlines: "trip" (an arm), or "warn" (adaptarm's emulator, when the runner
        # knows it drives one): counted in ``waived`` instead; ``late_cause`` (set by the runner) says
        # whose lateness it was, appended to the trip's detail or kept in ``waived["why"]``
        self.on_missed: str = "trip"
        self.late_cause: Callable[[], str | None] | None = None
        self.waived: dict[str, Any] = {"times": 0, "first_time": None, "most_in_row": 0, "why": None}

    def _trip(self, rule: str, joint: int | None, t: float, value: float, detail: str) -> Trip:
        if self.trip is None:
            self.trip = Trip(rule, joint, float(t), float(value), detail)
        return self.trip

    def check_reading(self, t: float, r: Reading, driving: bool) -> Trip | None:
        """The reading's rules; ``driving``: a non-zero PWM was commanded last cycle."""
        c = self.config
        n = self.n
        stacked = np.concatenate((r.q, r.dq, r.current, r.temperature))
        if not np.isfinite(stacked).all():  # one test in the common case; name the value only on a failure
            k = int(np.flatnonzero(~np.isfinite(stacked))[0])
            name, j = ("q", "dq", "current", "temperature")[k // n], k % n
            return self._trip("non_finite_reading", j + 1, t, float(stacked[k]), f"{name} is not finite")
        if np.any(r.error_bits):
            j = int(np.flatnonzero(np.asarray(r.error_bits) != 0)[0])
            return self._trip("hardware_error", j + 1, t, float(r.error_bits[j]), "the servo reports a hardware error")
        outside = (r.q < self.lower) | (r.q > self.upper)
        if outside.any():
            j = int(np.flatnonzero(outside)[0])
            return self._trip("position_limit", j + 1, t, float(np.degrees(r.q[j])),
                              f"angle outside [{np.degrees(self.lower[j]):.1f}, {np.degrees(self.upper[j]):.1f}] deg "
                              "(limits minus margin)")
        if c.speed_limit is not None:
            j = int(np.argmax(np.abs(r.dq)))
            if abs(r.dq[j]) > c.speed_limit:
                return self._trip("speed_limit", j + 1, t, float(r.dq[j]), f"|speed| above {c.speed_limit} rad/s")
        if c.temperature_limit is not None:
            j = int(np.argmax(r.temperature))
            if r.temperature[j] > c.temperature_limit:
                return self._trip("temperature", j + 1, t, float(r.temperature[j]), f"above {c.temperature_limit} C")
        if c.frozen_cycles is not None:
            # stale feedback, per joint: its whole reading repeats, or its angle stands still while its
            # speed channel says it moved by more than a few encoder counts
            last = self._last
            if last is None or not driving:
                self._same[:] = 0
                self._same_all[:] = 0
                self._moved[:] = 0.0
            else:
                same_q = r.q == last[0]
                same_all = same_q & (r.dq == last[1]) & (r.current == last[2])
                self._same = np.where(same_q, self._same + 1, 0)
                self._same_all = np.where(same_all, self._same_all + 1, 0)
                self._moved = np.where(same_q, self._moved + np.abs(r.dq) * self.period, 0.0)
            self._last = (np.array(r.q, dtype=float), np.array(r.dq, dtype=float), np.array(r.current, dtype=float))
            stale = (self._same_all >= c.frozen_cycles) | ((self._same >= c.frozen_cycles) & (self._moved > STILL_RAD))
            if np.any(stale):
                j = int(np.flatnonzero(stale)[0])
                return self._trip("frozen_reading", j + 1, t, float(self._same[j]),
                                  f"the same reading {int(self._same[j])} cycles in a row while driving (stale or lost "
                                  "feedback)")
        return None

    def check_command(self, t: float, duty: FloatArray) -> Trip | None:
        if not np.isfinite(duty).all():
            j = int(np.flatnonzero(~np.isfinite(duty))[0])
            return self._trip("non_finite_command", j + 1, t, float(duty[j]), "the PWM command is not finite")
        j = int(np.argmax(np.abs(duty)))
        if abs(duty[j]) > self.config.pwm_cap + 1e-12:
            return self._trip("pwm_cap", j + 1, t, float(duty[j]), f"|duty| above the cap {self.config.pwm_cap}")
        return None

    def check_timing(self, t: float, missed: bool, skipped: int = 0) -> Trip | None:
        """After a cycle: ``skipped`` cycles were skipped before it (each a missed deadline), and the
        cycle itself ``missed`` its deadline or not (on time: the count in a row starts again).

        With ``on_missed = "warn"`` reaching ``max_missed_in_row`` does not trip: ``waived`` counts the
        times it was reached (once per run of misses), the first time, the longest run, and why."""
        limit = self.config.max_missed_in_row
        for miss in (skipped, int(missed)):
            before = self._missed_in_row
            self._missed_in_row += miss
            if limit is not None and self._missed_in_row >= limit:
                if self.on_missed != "warn":
                    why = self.late_cause() if self.late_cause is not None else None
                    return self._trip("missed_deadlines", None, t, float(self._missed_in_row),
                                      f"{self._missed_in_row} deadlines missed in a row" + (f": {why}" if why else ""))
                w = self.waived
                w["most_in_row"] = max(w["most_in_row"], self._missed_in_row)
                if before < limit:  # this run of misses reached the limit now
                    w["times"] += 1
                    if w["first_time"] is None:
                        w["first_time"] = float(t)
                        w["why"] = self.late_cause() if self.late_cause is not None else None
        if not missed:
            self._missed_in_row = 0
        return None

    def external(self, t: float, rule: str, detail: str) -> Trip:
        """A trip from outside the rules: a backend error, an exception, a signal."""
        return self._trip(rule, None, t, float("nan"), detail)
