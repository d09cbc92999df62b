"""Finding one's way (issue 21, item 12): ``scenarios`` as a short list and ``scenarios NAME`` with each
setting's unit, allowed values and meaning (``--json`` on both), help texts on every positional,
``--fidelity`` listing every level, the engine-fallback note on stderr, and one joint numbering."""

import argparse
import json

import pytest
from pydantic import Field

from adaptarm.cli import _parser, main
from adaptarm.laws import SAC
from adaptarm.scenarios import (
    FIDELITY_LEVELS,
    SettingsBlock,
    adaptive_gains,
    all_scenarios,
    get_scenario,
    register_controller,
    unregister_controller,
)
from adaptarm.scenarios.registry import describe_settings

BUILT_IN_SHOWN = ("thesis-ch4", "qarm-overdrive40", "qarm-deficiency20", "qarm-deficiency40", "qarm-deficiency60",
                  "qarm-deficiency80")


def test_scenarios_is_a_short_list_of_names_and_descriptions(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert len(lines) <= 25 and max(len(line) for line in lines) <= 80  # was 469 lines of every setting
    for name in BUILT_IN_SHOWN:
        assert name in out
    assert "two-link arm, 75 % actuator" in out and "QArm shoulder/elbow: 60 % deficiency, Table 5.4" in out
    descriptions = [get_scenario(name).description for name in all_scenarios()]
    assert len(set(descriptions)) == len(descriptions)  # each scenario says what it is: no two alike
    assert "gamma_phi_sac" not in out and "t_final" not in out  # the settings are for 'scenarios NAME'
    assert "controllers (every scenario): sac, bac, pac, pd, ct" in out and "adaptarm scenarios NAME" in out


def test_scenarios_json_lists_every_scenario(capsys):
    assert main(["scenarios", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in listed["scenarios"]] == list(all_scenarios())
    by_name = {s["name"]: s for s in listed["scenarios"]}
    assert (by_name["thesis-ch4"]["joints"], by_name["thesis-ch4"]["parameters"]) == (2, 5)
    assert by_name["qarm-deficiency60"]["parameters"] == 6 and by_name["thesis-ch4"]["available"] is True
    assert listed["controllers"][:5] == ["sac", "bac", "pac", "pd", "ct"]


def test_one_scenario_prints_every_setting_with_default_unit_range_and_meaning(capsys):
    assert main(["scenarios", "thesis-ch4"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(line) for line in lines) <= 80  # wrapped to the console, never cut
    scenario = get_scenario("thesis-ch4")
    for name in scenario.settings_model.model_fields:
        assert sum(line.startswith(f"  {name} = ") for line in lines) == 1, name
    assert "  t_final = 40.0 [s]" in lines and "  rate_hz = 1000.0 [Hz]" in lines and "  p1 = 3.473 [kg m^2]" in lines
    text = " ".join(line.strip() for line in lines)
    assert "final time; allowed: number in (0, 1e+06]; t_final * rate_hz in [1, 5e7] samples" in text
    assert "allowed: number > 0, or 2 of them (joint 1 first)" in text  # kr: per joint, numbered from 1
    assert "allowed: number > 0, or 5 of them (one per model parameter)" in text  # gamma_phi
    assert "allowed: 'sampled' or 'continuous'" in text and "delta[0] is the list's first entry, joint 1" in text
    for group in ("simulation", "controller gains", "effectiveness (true delta, step fault)"):
        assert group in lines


def test_one_scenario_as_json_holds_ranges_units_and_choices(capsys):
    assert main(["scenarios", "qarm-deficiency60", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    settings = {s["name"]: s for s in info["settings"]}
    model = get_scenario("qarm-deficiency60").settings_model
    assert list(settings) == [k for k in model.model_fields if k != "case"]  # the fixed one is not a setting
    assert settings["t_final"]["unit"] == "s" and settings["t_final"]["range"] == {"type": "number", "gt": 0.0, "le": 1e6}
    assert settings["pwm_limit"]["range"] == {"type": "number", "gt": 0.0, "le": 1.0}
    assert settings["fidelity"]["range"]["choices"] == list(FIDELITY_LEVELS) and settings["fidelity"]["default"] == "motor"
    assert settings["q0_deg"]["unit"] == "deg" and settings["current_limit_a"]["unit"] == "A"
    assert settings["gear_stiffness"]["unit"] == "N m/rad" and settings["gear_stiffness"]["description"] == \
        "the gear's contact stiffness"  # the unit moved out of the text into its own field
    assert (settings["kr"]["per"], settings["gamma_phi"]["per"], settings["m_L"]["per"]) == ("joint", "parameter", None)
    assert settings["delta"]["rule"] == "> -1 on every joint" and settings["kr"]["default"] == [40.0, 60.0]
    assert all(s["description"] for s in info["settings"])  # every setting says what it is


def test_an_unknown_scenario_is_exit_2_with_the_names_that_come_close(capsys):
    assert main(["scenarios", "thesis-c4"]) == 2
    err = capsys.readouterr().err
    assert "did you mean thesis-ch4?" in err and "Traceback" not in err


def test_a_plugin_controllers_settings_are_listed_in_their_own_group():
    class IntegralBlock(SettingsBlock):
        ki_test: float = Field(0.0, ge=0, description="integral gain [1/s]")

    register_controller("sac-ki-test", lambda model, s: SAC(model, **adaptive_gains(model, s)), settings=IntegralBlock)
    try:
        settings = {s["name"]: s for s in describe_settings(get_scenario("thesis-ch4"))}
        ki = settings["ki_test"]
        assert (ki["group"], ki["unit"], ki["description"], ki["kind"]) == \
            ("controller sac-ki-test", "1/s", "integral gain", "number >= 0")
    finally:
        unregister_controller("sac-ki-test")


def _subparsers(parser: argparse.ArgumentParser, path: str = "adaptarm"):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subparsers(sub, f"{path} {name}")


def test_every_positional_of_every_command_has_a_help_text():
    missing = [f"{path}: {action.dest}" for path, parser in _subparsers(_parser()) for action in parser._actions
               if not action.option_strings and not isinstance(action, argparse._SubParsersAction) and not action.help]
    assert missing == []
    commands = dict(_subparsers(_parser()))
    for command in ("adaptarm hw run", "adaptarm hw emulate", "adaptarm hw check"):
        assert "hardware configuration (TOML" in commands[command].format_help()


def test_fidelity_help_lists_every_level():
    campaign = dict(_subparsers(_parser()))["adaptarm campaign"]
    text = " ".join(next(a.help for a in campaign._actions if "--fidelity" in a.option_strings).split())
    assert all(level in text for level in FIDELITY_LEVELS), text


class _PythonOnlySAC(SAC):
    """SAC with its law overridden in Python: ``engine="auto"`` keeps such a run on Python and says why."""

    def evaluate(self, x, t, q, dq, qd, dqd, ddqd):
        return super().evaluate(x, t, q, dq, qd, dqd, ddqd)


def test_the_engine_fallback_note_goes_to_stderr(capsys):
    register_controller("sac-python-only", lambda model, s: _PythonOnlySAC(model, **adaptive_gains(model, s)))
    try:
        assert main(["run", "thesis-ch4", "--controller", "sac-python-only", "--set", "t_final=0.05"]) == 0
    finally:
        unregister_controller("sac-python-only")
    captured = capsys.readouterr()
    assert "engine: python, because" in captured.err and "_PythonOnlySAC.evaluate" in captured.err
    assert "engine: python" not in captured.out and "average error" in captured.out  # the run's own output


@pytest.mark.parametrize("command", [["scenarios", "thesis-ch4", "--json"], ["scenarios", "--json"]])
def test_scenarios_json_is_one_object_on_stdout(capsys, command):
    assert main(command) == 0
    captured = capsys.readouterr()
    assert isinstance(json.loads(captured.out), dict) and captured.out.count("\n") == 1
