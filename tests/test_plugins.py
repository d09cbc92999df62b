"""Scenarios and controllers from a user package appear in the CLI, verify and sweeps without
editing adaptarm: entry points, and the registries they fill."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from adaptarm.errors import ParameterError
from adaptarm.laws import PD
from adaptarm.scenarios import get_scenario, register_controller, unregister_controller

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_plugin() -> str:
    """The plugin module printed in the README's *Your own scenario and controller* section."""
    text = README.read_text()
    start = text.index("```python\n# my_arm_plugin.py") + len("```python\n")
    return text[start: text.index("```", start)]


PLUGIN = _readme_plugin() + textwrap.dedent('''


    def broken():
        raise RuntimeError("this plugin is broken")
''')
ENTRY_POINTS = textwrap.dedent('''
    [adaptarm.scenarios]
    light-arm = my_arm_plugin:LightArm
    broken = my_arm_plugin:broken

    [adaptarm.controllers]
    stiff-pd = my_arm_plugin:stiff_pd
''')


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory):
    root = tmp_path_factory.mktemp("plugin")
    (root / "my_arm_plugin.py").write_text(PLUGIN)
    info = root / "my_arm_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-arm-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return root


def _cli(plugin_path: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(plugin_path), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "adaptarm.cli", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=600)


def test_an_installed_plugin_scenario_and_controller_run_from_the_cli(plugin_path, tmp_path):
    listed = _cli(plugin_path, "scenarios", cwd=tmp_path)
    assert listed.returncode == 0 and "light-arm" in listed.stdout and "stiff-pd" in listed.stdout
    assert "broken" in listed.stderr and "not loaded" in listed.stderr  # a broken plugin is named, not fatal
    assert "thesis-ch4" in listed.stdout
    for controller in ("pac", "stiff-pd"):
        done = _cli(plugin_path, "run", "light-arm", "--controller", controller, "--set", "payload=0.2", "--json",
                    cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        summary = json.loads(done.stdout)
        assert summary["scenario"] == "light-arm" and summary["settings"]["payload"] == 0.2
    assert summary["controller_settings"]["kp"] == [60.0, 60.0]  # 4 x the block's default kp of 15
    bad = _cli(plugin_path, "run", "light-arm", "--set", "payload=-1", cwd=tmp_path)
    assert bad.returncode == 2 and "payload" in bad.stderr and "Traceback" not in bad.stderr
    # the plugin starts on its trajectory with exact estimates: V and dV/dt stay at round-off (1e-22), where
    # the identity is judged by its absolute floor, not relative to a near-zero rate (issue 21, item 6)
    checked = _cli(plugin_path, "verify", "light-arm", "--controller", "pac", "--horizon", "1", "--json", cwd=tmp_path)
    checks = {c["name"]: c for c in json.loads(checked.stdout)["checks"]}
    assert checked.returncode == 1 and checks["lyapunov_identity_pac"]["passed"], checks["lyapunov_identity_pac"]
    assert "vacuous" in checks["lyapunov_proof_pac"]["detail"]  # nothing moved: the projection was never tested
    checked = _cli(plugin_path, "verify", "light-arm", "--controller", "bac", "--horizon", "1", "--json", cwd=tmp_path)
    failed = [c["name"] for c in json.loads(checked.stdout)["checks"] if not c["passed"]]
    assert checked.returncode == 0 and not failed, failed


def test_a_controller_registered_in_a_script_is_available_in_every_scenario():
    register_controller("soft-pd", lambda model, s: PD(model, kp=1.0, kd=1.0))
    try:
        for name in ("thesis-ch4", "qarm-deficiency60"):
            scenario = get_scenario(name)
            assert "soft-pd" in scenario.controllers
            setup = scenario.build(scenario.settings({"t_final": 0.1}), "soft-pd")
            assert setup.controller.kp.tolist() == [1.0, 1.0]
        with pytest.raises(ParameterError, match="built-in"):
            register_controller("pac", lambda model, s: PD(model, kp=1.0, kd=1.0))
        with pytest.raises(ParameterError, match="already registered"):
            register_controller("soft-pd", lambda model, s: PD(model, kp=2.0, kd=1.0))
    finally:
        unregister_controller("soft-pd")
    assert "soft-pd" not in get_scenario("thesis-ch4").controllers


def test_a_built_in_scenario_cannot_be_replaced():
    from adaptarm.scenarios import register_scenario, unregister_scenario

    with pytest.raises(ParameterError, match="built-in scenario"):
        register_scenario(type(get_scenario("thesis-ch4"))(), replace=True)
    with pytest.raises(ParameterError, match="built-in scenario"):
        unregister_scenario("thesis-ch4")


def test_a_gamma_phi_given_by_the_user_applies_to_every_law():
    scenario = get_scenario("qarm-overdrive40")
    default = scenario.settings()
    assert [default.gamma_phi_for(c) for c in ("sac", "bac", "pac")] == [1.0, 3.0, 3.0]
    mine = scenario.settings({"gamma_phi": 2.0})
    assert [mine.gamma_phi_for(c) for c in ("sac", "bac", "pac")] == [2.0, 2.0, 2.0]
    both = scenario.settings({"gamma_phi": 2.0, "gamma_phi_bac": 5.0})
    assert [both.gamma_phi_for(c) for c in ("sac", "bac", "pac")] == [2.0, 5.0, 2.0]
