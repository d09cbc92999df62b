"""The qarm backend against a recording fake of the Quanser SDK's ``HIL`` class: board options,
channel numbers and the order of calls as qarm.md gives them, and zero PWM on every exit path."""

import sys
import types

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware import build_setup, load_log, parse_config, run
from adaptarm.hardware.runner import make_backend


class FakeHILError(Exception):
    def get_error_message(self):
        return f"fake HIL error: {self.args[0]}"


class FakeHIL:
    """Records every call; the 'arm' moves its shoulder and elbow with the PWM written to it."""

    instances: list = []

    def __init__(self):
        self.calls = []
        self.q = np.zeros(5)
        self.pwm = np.zeros(5)
        self.fail_read_at = None
        self.reads = 0
        self.watchdog = None  # the armed timeout [s]
        self.watchdog_refused = FakeHIL.refuse_watchdog
        self.expire_at_reload = None  # the reload that finds the watchdog expired (the host was silent)
        self.reloads = 0
        self.expired = False
        FakeHIL.instances.append(self)

    refuse_watchdog = False

    def watchdog_set_other_expiration_state(self, channels, n, states):
        self.calls.append(("watchdog_expiration", tuple(channels), n, tuple(states)))
        if self.watchdog_refused:
            raise FakeHILError("the board does not support a watchdog")

    def watchdog_start(self, timeout):
        self.calls.append(("watchdog_start", timeout))
        self.watchdog = timeout

    def watchdog_reload(self):
        self.calls.append(("watchdog_reload",))
        self.reloads += 1
        if self.expire_at_reload is not None and self.reloads >= self.expire_at_reload:
            self.expired = True
            self.pwm[:] = 0.0  # the expiration state
        return not self.expired

    def watchdog_is_expired(self):
        self.calls.append(("watchdog_is_expired",))
        return self.expired

    def watchdog_clear(self):
        self.calls.append(("watchdog_clear",))
        self.expired = False

    def watchdog_stop(self):
        self.calls.append(("watchdog_stop",))
        self.watchdog = None

    def open(self, board, identifier):
        self.calls.append(("open", board, identifier))

    def is_valid(self):
        self.calls.append(("is_valid",))
        return True

    def set_card_specific_options(self, options, length):
        self.calls.append(("options", options, length))

    def read(self, ach, nach, pch, npch, dch, ndch, och, noch, abuf, pbuf, dbuf, obuf):
        self.reads += 1
        if self.fail_read_at is not None and self.reads >= self.fail_read_at:
            raise FakeHILError("USB cable pulled")
        self.calls.append(("read", tuple(ach), nach, pch, npch, dch, ndch, tuple(och), noch))
        self.q[1:3] += 0.002 * 0.5 * self.pwm[1:3]  # a crude arm: moves with its PWM
        abuf[:] = 0.1 * self.pwm
        obuf[0:5], obuf[5:10], obuf[10:15], obuf[15:20] = self.q, 0.5 * self.pwm, 35.0, self.pwm

    def write(self, ach, nach, pch, npch, dch, ndch, och, noch, abuf, pbuf, dbuf, obuf):
        if self.expired:
            raise FakeHILError("the watchdog has expired: outputs are held at their expiration states")
        self.calls.append(("write", tuple(och), noch, tuple(np.round(obuf, 12))))
        for ch, v in zip(och, obuf, strict=True):
            if 11000 <= ch <= 11004:
                self.pwm[ch - 11000] = v

    def close(self):
        self.calls.append(("close",))


@pytest.fixture
def fake_sdk(monkeypatch):
    hardware = types.ModuleType("quanser.hardware")
    hardware.HIL, hardware.HILError, hardware.MAX_STRING_LENGTH = FakeHIL, FakeHILError, 2048
    package = types.ModuleType("quanser")
    package.hardware = hardware
    monkeypatch.setitem(sys.modules, "quanser", package)
    monkeypatch.setitem(sys.modules, "quanser.hardware", hardware)
    FakeHIL.instances.clear()
    FakeHIL.refuse_watchdog = False
    return FakeHIL


CFG = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 0.2, "soft_start": 0.0}


def backend_run(cfg, tmp_path, **kw):
    setup = build_setup(cfg)
    return run(cfg, make_backend("qarm", cfg, setup), tmp_path, setup=setup, paced=False, **kw)


def test_call_sequence_channels_and_board_options_follow_qarm_md(fake_sdk, tmp_path):
    out = backend_run(parse_config(CFG), tmp_path)
    assert out.status == "completed"
    calls = fake_sdk.instances[0].calls
    assert calls[0] == ("open", "qarm_usb", "0") and calls[1] == ("is_valid",)
    assert calls[2][0] == "options" and calls[2][2] == 2048
    # the board watchdog: the PWM channels expire to zero duty, armed for 5 periods (10 ms at 500 Hz)
    assert calls[3] == ("watchdog_expiration", (11000, 11001, 11002, 11003), 4, (0.0, 0.0, 0.0, 0.0))
    assert calls[4] == ("watchdog_start", pytest.approx(0.010))
    calls = calls[:3] + [c for c in calls[5:] if c != ("watchdog_reload",)]
    assert fake_sdk.instances[0].reloads == 101  # one reload before each write
    options = dict(item.split("=") for item in calls[2][1].strip(";").split(";"))
    assert options["j1_mode"] == "1" and options["j2_mode"] == "1"  # shoulder, elbow in PWM mode
    assert options["j0_mode"] == "0" and options["j3_mode"] == "0"  # base and wrist hold position
    reads = [c for c in calls if c[0] == "read"]
    writes = [c for c in calls if c[0] == "write"]
    assert reads[0][1:3] == ((5, 6, 7, 8, 9), 5) and reads[0][3:7] == (None, 0, None, 0)
    assert reads[0][7] == (1000, 1001, 1002, 1003, 1004, 3000, 3001, 3002, 3003, 3004, 10000, 10001, 10002, 10003,
                           10004, 11000, 11001, 11002, 11003, 11004) and reads[0][8] == 20
    assert writes[0][1:3] == ((1000, 1003, 11001, 11002), 4)
    assert writes[0][3][:2] == (0.0, 0.0)  # the fake arm's base and wrist angles at open
    # at open one read (the base and wrist hold where they are), then one read and one write per cycle
    kinds = [c[0] for c in calls[3:-3]]
    assert kinds[:7] == ["read"] + ["read", "write"] * 3 and len(reads) == 102
    assert any(abs(w[3][2]) > 0 for w in writes[:-1])  # the arm was driven
    # the end: the watchdog looked at, zero PWM on every PWM channel, the watchdog stopped, close
    assert calls[-4] == ("watchdog_is_expired",)
    assert calls[-3] == ("write", (11000, 11001, 11002, 11003), 4, (0.0, 0.0, 0.0, 0.0))
    assert calls[-2] == ("watchdog_stop",) and calls[-1] == ("close",)
    assert load_log(tmp_path).t.shape[0] == 101


def _with_card_fault(cfg, setup, **fault):
    """A qarm backend whose fake card gets ``fault`` (attributes of FakeHIL) once it is open."""
    backend = make_backend("qarm", cfg, setup)
    real_open = backend.open

    def open_then_fault():
        real_open()
        for name, value in fault.items():
            setattr(backend.card, name, value)

    backend.open = open_then_fault
    return backend


def _ends_with_zero_pwm_and_close(calls):
    return (calls[-3] == ("write", (11000, 11001, 11002, 11003), 4, (0.0, 0.0, 0.0, 0.0))
            and calls[-2] == ("watchdog_stop",) and calls[-1] == ("close",))


def test_zero_pwm_on_every_exit_path(fake_sdk, tmp_path, monkeypatch):
    # a supervisor trip (the PWM cap)
    out = backend_run(parse_config({**CFG, "supervisor": {"pwm_cap": 0.01}}), tmp_path / "trip")
    assert out.status == "tripped" and _ends_with_zero_pwm_and_close(fake_sdk.instances[-1].calls)
    # a communication error from the SDK
    cfg = parse_config(CFG)
    setup = build_setup(cfg)
    out = run(cfg, _with_card_fault(cfg, setup, fail_read_at=20), tmp_path / "usb", setup=setup, paced=False)
    assert out.status == "tripped" and out.trip.rule == "communication" and "USB cable pulled" in out.trip.detail
    assert _ends_with_zero_pwm_and_close(fake_sdk.instances[-1].calls)
    # an exception in the controller, and Ctrl-C
    for error, status in ((RuntimeError("bug in a user law"), "error"), (KeyboardInterrupt(), "interrupted")):
        setup = build_setup(cfg)
        calls = {"n": 0}
        evaluate = setup.controller.evaluate

        def failing(*args, _error=error, _calls=calls, _evaluate=evaluate):
            _calls["n"] += 1
            if _calls["n"] > 30:
                raise _error
            return _evaluate(*args)

        setup.controller.evaluate = failing
        config = parse_config({**CFG, "engine": "python"})
        if status == "error":
            with pytest.raises(RuntimeError, match="bug in a user law"):
                run(config, make_backend("qarm", config, setup), tmp_path / status, setup=setup, paced=False)
        else:
            out = run(config, make_backend("qarm", config, setup), tmp_path / status, setup=setup, paced=False)
            assert out.status == "interrupted"
        assert _ends_with_zero_pwm_and_close(fake_sdk.instances[-1].calls)
        assert load_log(tmp_path / status).meta["status"] == status


def test_without_the_sdk_the_command_says_what_is_missing(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)  # import fails as if not installed
    cfg_file = tmp_path / "qarm.toml"
    cfg_file.write_text('scenario = "qarm-deficiency60"\n')
    assert main(["hw", "run", str(cfg_file), "--backend", "qarm", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Quanser SDK" in err and "Traceback" not in err
    with pytest.raises(ParameterError, match="Quanser SDK"):
        make_backend("qarm", parse_config(CFG), build_setup(parse_config(CFG)))


def test_an_expired_board_watchdog_trips_the_run_and_the_stop_clears_it(fake_sdk, tmp_path):
    cfg = parse_config(CFG)
    setup = build_setup(cfg)
    # the host was silent past the timeout before cycle 40
    out = run(cfg, _with_card_fault(cfg, setup, expire_at_reload=40), tmp_path, setup=setup, paced=False)
    assert out.status == "tripped" and out.trip.rule == "communication" and "watchdog expired" in out.trip.detail
    assert out.stop_errors == []
    calls = fake_sdk.instances[-1].calls
    assert calls[-5:-3] == [("watchdog_is_expired",), ("watchdog_clear",)]
    assert _ends_with_zero_pwm_and_close(calls)


def test_a_board_without_a_watchdog_is_refused_unless_switched_off(fake_sdk, tmp_path):
    FakeHIL.refuse_watchdog = True
    out = backend_run(parse_config(CFG), tmp_path / "refused")
    assert out.status == "tripped" and out.trip.rule == "communication"
    assert "watchdog" in out.trip.detail and 'watchdog_ms = "off"' in out.trip.detail
    assert not any(c[0] == "read" for c in fake_sdk.instances[-1].calls)  # nothing moved
    out = backend_run(parse_config({**CFG, "qarm": {"watchdog_ms": "off"}}), tmp_path / "off")
    assert out.status == "completed"
    calls = fake_sdk.instances[-1].calls
    assert not any(c[0].startswith("watchdog") for c in calls)
    assert calls[-2] == ("write", (11000, 11001, 11002, 11003), 4, (0.0, 0.0, 0.0, 0.0)) and calls[-1] == ("close",)
    assert load_log(tmp_path / "off").meta["backend"]["watchdog_ms"] == "off"


def test_the_board_watchdog_setting(fake_sdk):
    cfg = parse_config({**CFG, "qarm": {"watchdog_ms": 50}})
    assert make_backend("qarm", cfg, build_setup(cfg)).watchdog_s == pytest.approx(0.05)
    slow = parse_config({**CFG, "settings": {"rate_hz": 100.0}, "qarm": {"watchdog_ms": 15.0}})
    with pytest.raises(ParameterError, match="qarm.watchdog_ms"):  # under two 10 ms periods
        make_backend("qarm", slow, build_setup(slow))
    for bad in (0.0, -5.0, 1e6):
        with pytest.raises(ParameterError, match="qarm.watchdog_ms"):
            parse_config({**CFG, "qarm": {"watchdog_ms": bad}})


def test_a_failed_zero_pwm_leaves_the_board_watchdog_running(fake_sdk, tmp_path):
    cfg = parse_config(CFG)
    setup = build_setup(cfg)
    backend = make_backend("qarm", cfg, setup)
    backend.open()
    backend.write(np.array([0.3, 0.3]))

    def unplugged(*args):
        raise FakeHILError("USB cable pulled")

    backend.card.write = unplugged
    backend.stop()
    calls = [c[0] for c in backend.card.calls]
    assert backend.stop_failures and "watchdog_stop" not in calls  # it expires on its own, zeroing the PWM
    assert backend.card.watchdog is not None
