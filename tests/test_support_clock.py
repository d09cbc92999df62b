"""The simulated clock the hardware tests drive (tests/support_clock.py): it moves only when asked, runs
what is scheduled at its times once and in order, and never goes back."""

import pytest

from .support_clock import START, FakeClock, load_factor


def test_the_fake_clock_moves_only_when_asked_and_acts_at_its_times():
    clock = FakeClock(tick=1e-6)
    assert clock.peek() == clock.peek() == START  # peeking does not move it
    assert clock() == pytest.approx(START + 1e-6, abs=1e-12)  # a reading moves it one tick
    seen, settled = [], []
    clock.before_move.append(lambda: settled.append(clock.now))
    clock.at(0.5, lambda: seen.append(("late", round(clock.elapsed, 9))))
    clock.at(0.2, lambda: seen.append(("early", round(clock.elapsed, 9))))
    clock.sleep(0.3)
    assert seen == [("early", 0.300001)] and clock.elapsed == pytest.approx(0.300001, abs=1e-12)
    clock.sleep(-1.0)  # a sleep for a time already past: no move
    assert clock.elapsed == pytest.approx(0.300001, abs=1e-12)
    clock.advance(0.3)
    assert seen == [("early", 0.300001), ("late", 0.600001)] and clock.fired == pytest.approx([0.2, 0.5], abs=1e-12)
    assert len(settled) == 3  # before each sleep and advance, not before a reading's tick
    clock()
    assert len(settled) == 3
    with pytest.raises(ValueError, match="does not go back"):
        clock.advance(-1e-3)
    with pytest.raises(ValueError, match="tick"):
        FakeClock(tick=0.0)


def test_the_load_factor_is_at_least_one():
    assert load_factor() >= 1.0
