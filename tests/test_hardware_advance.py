"""The sim backend's multi-period advance (what the bus emulator's plant thread calls): the same plant
and sensor, bit for bit, as writing and reading once per period, on both engines."""

import numpy as np
import pytest

from adaptarm.hardware import BackendError, SimBackend, build_setup, parse_config

CFG = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 1.0, "settings": {"rate_hz": 1000.0}}


def _duties(m: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.uniform(-0.4, 0.4, size=(m, 2))


@pytest.mark.parametrize("engine", ["auto", "python"])
def test_advance_many_is_one_write_and_read_per_row(engine):
    setup = build_setup(parse_config(CFG))
    one, many = SimBackend(setup, engine=engine), SimBackend(setup, engine=engine)
    if engine == "auto":
        assert many.engine == "compiled"  # the compiled call, which releases the GIL, is what is tested
    rows = _duties(37)
    for backend in (one, many):
        backend.open()
        backend.read()
    many.prepare_advance()  # compiles it on copies: the plant must not move
    assert many.k == one.k == 1 and np.array_equal(many.z, one.z)
    for row in rows:
        one.write(row)
        last = one.read()
    got = many.advance_many(rows[:20])
    got = many.advance_many(rows[20:])
    assert many.k == one.k == 38
    np.testing.assert_array_equal(many.z, one.z)
    np.testing.assert_array_equal(many.sensor_state, one.sensor_state)
    for name in ("q", "dq", "current", "pwm", "temperature", "error_bits"):
        np.testing.assert_array_equal(getattr(got, name), getattr(last, name), err_msg=name)
    assert many.writes[-1].tolist() == rows[-1].tolist() and len(many.writes) == len(one.writes)


def test_advance_many_with_no_rows_moves_nothing_and_with_the_torque_off_applies_zero():
    setup = build_setup(parse_config(CFG))
    a, b = SimBackend(setup), SimBackend(setup)
    with pytest.raises(BackendError, match="before its first read"):
        a.advance_many(_duties(1))
    for backend in (a, b):
        backend.open()
        backend.read()
    z = a.z.copy()
    assert a.advance_many(np.zeros((0, 2))) is None and np.array_equal(a.z, z) and a.k == 1
    a.stop()  # torque off (still open): whatever is asked, zero duty
    a.advance_many(_duties(5))
    for _ in range(5):
        b.write(np.zeros(2))
        b.read()
    np.testing.assert_array_equal(a.z, b.z)
    assert a.held.tolist() == [0.0, 0.0]
