"""Bad files exit 2 with one line naming the file (and the key), never a traceback: a TOML file that is
not UTF-8 or nests 3000 deep (a hardware configuration, a sweep spec, a column map), a hardware log's
run.json with a key missing or of the wrong type (identify and validate), and a soft start that
would overflow."""

import copy
import json
import shutil

import pytest

from adaptarm._toml import MAX_DEPTH, load_toml
from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware import parse_config

from .support_logs import sim_hw_log

NOT_UTF8 = b'scenario = "qarm-deficiency60"\ncontroller = "p\xe9c"\n'  # Latin-1, as an old editor saves it
DEEP = ("x = " + "[" * 3000 + "]" * 3000 + "\n").encode()
DEEP_TABLE = ("x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n").encode()


def _one_line_error(capsys, *names):
    err = " ".join(capsys.readouterr().err.split())  # the console wraps at 80 columns
    assert "Traceback" not in err and err.startswith("error: ") and err.count("error: ") == 1, err
    for name in names:
        assert name in err, (name, err)
    return err


def _command(kind, path, tmp_path):
    if kind == "config":
        return ["hw", "check", str(path)], "CONFIG"
    if kind == "spec":
        return ["sweep", str(path), "--out", str(tmp_path / "sweep")], "SPEC"
    (tmp_path / "run.csv").write_text("time,a\n0,0\n0.002,0\n")
    return ["identify", str(tmp_path / "run.csv"), "--map", str(path)], "--map"


@pytest.mark.parametrize("kind", ["config", "spec", "map"])
@pytest.mark.parametrize("content,what", [(NOT_UTF8, "is not UTF-8 text (byte 0xe9"),
                                          (DEEP, f"more than {MAX_DEPTH} levels deep"),
                                          (DEEP_TABLE, f"more than {MAX_DEPTH} levels deep")],
                         ids=["not-utf8", "deep-array", "deep-table"])
def test_a_toml_file_that_is_not_utf8_or_nests_too_deep_is_one_line_naming_it(tmp_path, capsys, kind, content, what):
    path = tmp_path / f"bad-{kind}.toml"
    path.write_bytes(content)
    argv, name = _command(kind, path, tmp_path)
    assert main(argv) == 2
    _one_line_error(capsys, f"{name}: {path}", what)


def test_the_toml_nesting_limit_is_the_stated_one(tmp_path):
    # the file's own table plus MAX_DEPTH arrays is allowed; one more is refused, naming the file
    (tmp_path / "edge.toml").write_text("x = " + "[" * MAX_DEPTH + "]" * MAX_DEPTH + "\n")
    value = load_toml(tmp_path / "edge.toml", "SPEC")["x"]
    for _ in range(MAX_DEPTH - 1):
        value = value[0]
    assert value == []
    (tmp_path / "over.toml").write_text("x = " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1) + "\n")
    with pytest.raises(ParameterError, match=f"over.toml nests arrays or tables more than {MAX_DEPTH}") as info:
        load_toml(tmp_path / "over.toml", "SPEC")
    assert info.value.parameter == "SPEC"
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbfa = 1\n")  # a byte-order mark is not an error
    assert load_toml(tmp_path / "bom.toml", "CONFIG") == {"a": 1}


@pytest.fixture(scope="module")
def hw_log(tmp_path_factory):
    return sim_hw_log(tmp_path_factory.mktemp("hw"), "pac", duration=1.0)


def _drop(key):
    def change(info):
        node = info
        *path, last = key.split(".")
        for part in path:
            node = node[part]
        del node[last]
    return change


def _set(key, value):
    def change(info):
        node = info
        *path, last = key.split(".")
        for part in path:
            node = node[part]
        node[last] = value
    return change


# (what is done to run.json, the key the message names)
DAMAGE = {
    "no columns": (_drop("columns"), "columns"),
    "no n_joints": (_drop("n_joints"), "n_joints"),
    "no n_state": (_drop("n_state"), "n_state"),
    "no n_bounded": (_drop("n_bounded"), "n_bounded"),
    "no config": (_drop("config"), "config"),
    "no scenario": (_drop("config.scenario"), "config.scenario"),
    "no controller": (_drop("config.controller"), "config.controller"),
    "n_joints a string": (_set("n_joints", "2"), "n_joints"),
    "n_joints a float": (_set("n_joints", 2.0), "n_joints"),
    "n_joints too many": (_set("n_joints", 3), "columns lacks q3"),
    "n_state null": (_set("n_state", None), "n_state"),
    "n_bounded a list": (_set("n_bounded", [1]), "n_bounded"),
    "columns a number": (_set("columns", 5), "columns"),
    "columns of numbers": (_set("columns", [1, 2]), "columns"),
    "columns too few": (_set("columns", ["t", "q1"]), "columns lacks"),
    "stage_outputs a number": (_set("stage_outputs", 3), "stage_outputs"),
    "stage_flags of numbers": (_set("stage_flags", [1]), "stage_flags"),
    "config a list": (_set("config", [1]), "config"),
    "settings a list": (_set("config.settings", [1]), "config.settings"),
    "unknown setting": (_set("config.settings", {"warp": 9}), "config.settings.warp"),
    "scenario a number": (_set("config.scenario", 3), "config.scenario"),
    "unknown scenario": (_set("config.scenario", "no-such-arm"), "config.scenario"),
    "soft_start a string": (_set("config.soft_start", "x"), "config.soft_start"),
    "soft_start 1e300": (_set("config.soft_start", 1e300), "config.soft_start"),
    "log_chunk a string": (_set("config.log_chunk", "x"), "config.log_chunk"),
    "samples a string": (_set("samples", "x"), "samples"),
    "log_format null": (_set("log_format", None), "log_format"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
@pytest.mark.parametrize("command", ["identify", "validate"])
def test_a_run_json_with_a_key_missing_or_of_the_wrong_type_is_one_line_naming_file_and_key(hw_log, tmp_path, capsys,
                                                                                           case, command):
    change, key = DAMAGE[case]
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    info = copy.deepcopy(json.loads((log / "run.json").read_text()))
    change(info)
    (log / "run.json").write_text(json.dumps(info))
    argv = [command, str(log)] + (["--out", str(tmp_path / "v")] if command == "validate" else [])
    assert main(argv) == 2
    _one_line_error(capsys, f"LOG: {log / 'run.json'}", key)


@pytest.mark.parametrize("content,what", [(b"[1, 2]", "is not a JSON object"),
                                          (b"[" * 3000 + b"]" * 3000, "nested too deep"),
                                          (b'{"columns": "\xff"}', "cannot be read")])
def test_a_run_json_that_is_no_object_nests_too_deep_or_is_not_text_is_refused(hw_log, tmp_path, capsys, content, what):
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    (log / "run.json").write_bytes(content)
    assert main(["identify", str(log)]) == 2
    _one_line_error(capsys, f"{log / 'run.json'}", what)


def test_a_soft_start_is_bounded_to_an_hour(tmp_path, capsys):
    assert parse_config({"soft_start": 3600.0}).soft_start == 3600.0
    for value in (1e300, 3600.5):
        with pytest.raises(ParameterError, match="less than or equal to 3600") as info:
            parse_config({"soft_start": value})
        assert info.value.parameter == "soft_start"
    (tmp_path / "arm.toml").write_text('scenario = "qarm-deficiency60"\nsoft_start = 1e300\n')
    assert main(["hw", "check", str(tmp_path / "arm.toml")]) == 2
    _one_line_error(capsys, "soft_start", "3600", "1e+300")
