"""A controller declares its own settings (issue 19, item 7): the README's ``sac-integral`` with its gain
``ki`` is run with ``--set ki=...``, swept over ``ki``, verified, and refused with a bad ``ki``; its
settings round-trip through ``summary.json``, ``run --json`` and a sweep's replay commands; a setting
named like a built-in one is refused at registration."""

from __future__ import annotations

import json
import re
import shlex
import sys
import textwrap
import warnings

import pytest
from pydantic import BaseModel, Field

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.laws import PD
from adaptarm.scenarios import (
    NonNegativeVector,
    PositiveVector,
    SettingsBlock,
    controller_names,
    controller_settings,
    get_scenario,
    register_controller,
    settings_hash,
    unregister_controller,
)

from .test_custom_controller import load_example

SHORT = ["--set", "t_final=0.3"]


@pytest.fixture(scope="module")
def readme(tmp_path_factory):
    """The README's custom-controller block: it registers ``sac-integral`` with ``ki``; removed afterwards."""
    try:
        yield load_example(tmp_path_factory.mktemp("readme"))
    finally:
        unregister_controller("sac-integral")
        sys.modules.pop("readme_custom_controller", None)
    assert "sac-integral" not in controller_names()
    assert "ki" not in get_scenario("thesis-ch4").settings_model.model_fields


def _run_json(capsys, *args: str) -> dict:
    assert main(["run", "thesis-ch4", *args, "--json"]) == 0, capsys.readouterr().err
    return json.loads(capsys.readouterr().out)


def test_run_sets_the_controllers_own_gain_and_it_acts(readme, capsys, tmp_path):
    two = _run_json(capsys, "--controller", "sac-integral", "--set", "ki=2", *SHORT, "--out", str(tmp_path / "r"))
    zero = _run_json(capsys, "--controller", "sac-integral", "--set", "ki=0", *SHORT)
    sac = _run_json(capsys, "--controller", "sac", *SHORT)
    assert two["settings"]["ki"] == 2.0 and zero["settings"]["ki"] == 0.0
    assert zero["metrics"]["ise"] == pytest.approx(sac["metrics"]["ise"], rel=1e-9)  # ki = 0 is SAC
    assert two["metrics"]["ise"] != pytest.approx(zero["metrics"]["ise"], rel=1e-6)  # the integral term acts
    per_joint = _run_json(capsys, "--controller", "sac-integral", "--set", "ki=[2,0]", *SHORT)
    assert per_joint["settings"]["ki"] == [2.0, 0.0]
    # summary.json holds ki; its settings give the same settings (and hash) again
    stored = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert stored["settings"]["ki"] == 2.0
    scenario = get_scenario("thesis-ch4")
    again = scenario.settings(stored["settings"])
    assert again.ki == 2.0 and settings_hash(again) == stored["settings_hash"] == two["settings_hash"]


def test_the_factory_reads_the_setting_from_the_settings(readme):
    scenario = get_scenario("thesis-ch4")
    setup = scenario.build(scenario.settings({"ki": [1.0, 3.0]}), "sac-integral")
    assert setup.controller.ki.tolist() == [1.0, 3.0]
    assert scenario.settings().ki == 1.0  # the block's default
    assert controller_settings("sac-integral") is readme.SACIntegralSettings
    # every scenario takes it, with its own number of joints
    qarm = get_scenario("qarm-deficiency60")
    built = qarm.build(qarm.settings({"ki": 0.5, "fidelity": "hardware"}), "sac-integral")
    assert built.controller.ki.tolist() == [0.5, 0.5]


@pytest.mark.parametrize(("value", "why"), [("-1", "greater than or equal to 0"), ("NaN", "finite"),
                                            ("true", "boolean"), ("abc", "number"), ("[1,2,3]", "one per joint")])
def test_a_bad_value_of_the_gain_exits_2_naming_it(readme, capsys, value, why):
    for command in (["run", "thesis-ch4", "--controller", "sac-integral"],
                    ["run", "thesis-ch4", "--controller", "pac"],  # validated whichever controller runs
                    ["verify", "thesis-ch4", "--controller", "sac-integral", "--horizon", "0.2"]):
        assert main([*command, "--set", f"ki={value}"]) == 2
        err = capsys.readouterr().err
        assert "ki" in err and why in err and "Traceback" not in err, err
    with pytest.raises(ParameterError) as info:
        get_scenario("qarm-deficiency60").settings({"ki": json.loads(value) if value != "abc" else value})
    assert info.value.parameter == "ki"


def test_an_unknown_key_lists_the_controllers_setting_and_other_controllers_ignore_it(readme, capsys):
    assert main(["run", "thesis-ch4", "--set", "kii=2"]) == 2
    err = " ".join(capsys.readouterr().err.split())  # the console wraps at 80 columns
    assert "kii" in err and "did you mean ki" in err and "valid keys" in err
    assert re.search(r"\bki\b", err.split("valid keys")[1])
    pac = _run_json(capsys, "--controller", "pac", *SHORT)
    pac_ki = _run_json(capsys, "--controller", "pac", "--set", "ki=5", *SHORT)
    assert pac_ki["metrics"] == pac["metrics"] and pac_ki["settings"]["ki"] == 5.0


def test_a_sweep_over_the_gain_runs_and_its_rows_replay(readme, tmp_path, capsys):
    from adaptarm.sweeps import load_runs

    spec = tmp_path / "ki.toml"
    spec.write_text(textwrap.dedent("""
        scenario = "thesis-ch4"
        controllers = ["sac-integral"]
        [settings]
        t_final = 0.3
        [[grid]]
        key = "ki"
        values = [0.0, 1.0, 2.0]
    """))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "s"), "--workers", "1"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    df = load_runs(tmp_path / "s")
    assert list(df["ki"]) == [0.0, 1.0, 2.0] and not df["diverged"].any() and (df["error"] == "").all()
    assert df["ise1"].nunique() == 3  # each ki gives another run
    argv = shlex.split(df["command"][2])[1:] + ["--json"]
    assert "ki=2.0" in argv
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["metrics"]["ise"][0] == df["ise1"][2]  # bit for bit
    # a bad grid point is refused before any run, naming the key
    spec.write_text(spec.read_text().replace("[0.0, 1.0, 2.0]", "[1.0, -1.0]"))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "bad"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "ki" in err and "Traceback" not in err
    # ki as a base setting of a spec, and one joint's entry varied
    spec.write_text(spec.read_text().replace('key = "ki"\nvalues = [1.0, -1.0]', 'key = "ki[1]"\nvalues = [0.5]')
                    .replace("t_final = 0.3", "t_final = 0.3\nki = [2.0, 0.0]"))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "j"), "--workers", "1"]) == 0, capsys.readouterr().err
    row = load_runs(tmp_path / "j")
    assert "ki=[2.0,0.5]" in row["command"][0]


def test_verify_runs_with_the_gain(readme, capsys):
    results = {}
    for ki in ("0", "2"):
        code = main(["verify", "thesis-ch4", "--controller", "sac-integral", "--set", f"ki={ki}", "--horizon", "0.5",
                     "--json"])
        assert code in (0, 1)
        results[ki] = {c["name"]: c for c in json.loads(capsys.readouterr().out)["checks"]}
    identity = "lyapunov_identity_sac-integral"
    # with ki = 0 the law is SAC and SAC's Lyapunov identity holds along the run; the integral term breaks it
    assert results["0"][identity]["passed"] and not results["2"][identity]["passed"]


class _Law:
    """A factory for the registration tests: PD with the built-in gains."""

    def __call__(self, model, s):
        return PD(model, kp=s.kp, kd=s.kd)


def _block(**fields):
    annotations = {k: v[0] for k, v in fields.items()}
    return type("Block", (SettingsBlock,), {"__annotations__": annotations, **{k: v[1] for k, v in fields.items()}})


def test_a_clash_with_a_built_in_setting_is_refused_at_registration(readme):
    for name, definition in (("kr", (float, 2.0)), ("t_final", (float, 1.0)), ("omega", (float, 1.0)),
                             ("per_joint", (float, 1.0)), ("n_joints", (int, 2))):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Field name .* shadows an attribute", UserWarning)  # pydantic's own
            block = _block(**{name: definition})
        with pytest.raises(ParameterError, match=f"'{name}'") as info:
            register_controller("clash", _Law(), settings=block)
        assert info.value.parameter == "settings"
        assert "clash" not in controller_names()
    # the very definition of the built-in kr is accepted (it is the same setting)
    register_controller("same", _Law(), settings=_block(kr=(PositiveVector, Field(1.0))))
    try:
        assert get_scenario("thesis-ch4").settings({"kr": 2.0}).kr == 2.0
    finally:
        unregister_controller("same")
    # another controller's ki: shared when declared alike, refused otherwise, naming the controller
    register_controller("alike", _Law(), settings=_block(ki=(NonNegativeVector, Field(1.0))))
    unregister_controller("alike")
    with pytest.raises(ParameterError, match="sac-integral"):
        register_controller("other-ki", _Law(), settings=_block(ki=(PositiveVector, Field(3.0))))
    assert "other-ki" not in controller_names()
    # a settings class that is not a SettingsBlock (no strict rules) is refused
    with pytest.raises(ParameterError, match="SettingsBlock"):
        register_controller("loose", _Law(), settings=type("Loose", (BaseModel,), {"__annotations__": {"x": float}}))


def test_the_factory_can_carry_its_block_and_unregistering_removes_it(readme, capsys):
    factory = _Law()
    factory.settings = _block(sigma=(NonNegativeVector, Field(0.1)))  # as an entry point's object gives it
    register_controller("sigma-pd", factory)
    try:
        assert get_scenario("planar3").settings_model.model_fields["sigma"].default == 0.1
        assert _run_json(capsys, "--controller", "sigma-pd", "--set", "sigma=0.5", *SHORT)["settings"]["sigma"] == 0.5
        assert main(["run", "thesis-ch4", "--controller", "sigma-pd", "--set", "sigma=-1"]) == 2
        assert "sigma" in capsys.readouterr().err
    finally:
        unregister_controller("sigma-pd")
    with pytest.raises(ParameterError, match="unknown setting"):
        get_scenario("thesis-ch4").settings({"sigma": 0.5})


def test_a_plugin_scenario_that_declares_the_setting_otherwise_is_refused_naming_it(readme):
    from adaptarm.scenarios import ThesisCh4, ThesisCh4Settings

    class Own(ThesisCh4Settings):
        ki: float = 7.0

    class OwnKi(ThesisCh4):
        name = "own-ki"
        settings_model = Own

    with pytest.raises(ParameterError) as info:
        OwnKi().settings()
    assert info.value.parameter == "ki" and "sac-integral" in str(info.value)


def test_settings_with_the_controllers_own_pickle_and_copy(readme):
    import copy
    import pickle

    scenario = get_scenario("thesis-ch4")
    s = scenario.settings({"ki": [2.0, 1.0]})
    again = pickle.loads(pickle.dumps(s))
    assert type(again) is type(s) and again == s and again.ki == [2.0, 1.0]
    assert copy.deepcopy(s) == s and s.model_copy(update={"ki": 3.0}).ki == 3.0


PLUGIN = '''
from pydantic import Field

import adaptarm as aa
from adaptarm.scenarios import PositiveVector, SettingsBlock


class ScaledPDSettings(SettingsBlock):
    pd_scale: PositiveVector = Field(1.0, description="factor on the built-in kp")


def scaled_pd(model, s):
    return aa.PD(model, kp=s.pd_scale * s.per_joint("kp"), kd=s.kd)


scaled_pd.settings = ScaledPDSettings
'''


def test_an_entry_point_factory_carries_its_settings(tmp_path):
    import os
    import subprocess

    (tmp_path / "ki_plugin.py").write_text(PLUGIN)
    info = tmp_path / "ki_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ki-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[adaptarm.controllers]\nscaled-pd = ki_plugin:scaled_pd\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "MPLBACKEND": "Agg"}

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "adaptarm.cli", "run", "thesis-ch4", "--controller", "scaled-pd",
                               "--set", "t_final=0.2", "--set", "engine=python", *args], capture_output=True, text=True,
                              env=env, cwd=tmp_path, timeout=600)

    done = cli("--set", "pd_scale=2", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["settings"]["pd_scale"] == 2.0 and summary["controller_settings"]["kp"] == [30.0, 30.0]
    bad = cli("--set", "pd_scale=-1")
    assert bad.returncode == 2 and "pd_scale" in bad.stderr and "Traceback" not in bad.stderr
