"""The hardware log's per-batch checksums: a single-byte flip anywhere in ``log.arrow`` is refused, naming
the file and the batch, or provably harmless (the values loaded are the very same); a closed log cut
short (a copy that stopped) and a log left open by a crash still load up to their last complete batch."""

import json
import shutil
import warnings

import numpy as np
import pyarrow as pa
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware.log import CHECKSUM_KEY, DamagedLogWarning, read_log_table

from .support_logs import sim_hw_log


@pytest.fixture(scope="module")
def hw_log(tmp_path_factory):
    return sim_hw_log(tmp_path_factory.mktemp("hw"), "pac", duration=1.0)  # 501 samples: 0 + 250 + 250 + 1


def _batch_ends(path):
    """Where the schema and each complete batch end in the stream (byte offsets)."""
    with pa.OSFile(str(path), "rb") as f:
        reader = pa.ipc.open_stream(f)
        ends = [f.tell()]
        while True:
            try:
                reader.read_next_batch()
            except (StopIteration, OSError, pa.ArrowInvalid):  # the end, or a cut batch
                return ends
            ends.append(f.tell())


def _values(folder):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning is not a quiet load
        info, table = read_log_table(folder)
    return info, np.column_stack([c.to_numpy() for c in table.columns]) if table.num_rows else np.zeros((0, 0))


def _flip_all(log, offsets, rng, expected):
    """Flip one byte at each offset (a random non-zero mask); each load must be refused, naming log.arrow,
    or give exactly ``expected``.  Returns how many were refused."""
    data = (log / "log.arrow").read_bytes()
    refused = 0
    for off in offsets:
        damaged = bytearray(data)
        damaged[off] ^= int(rng.integers(1, 256))
        (log / "log.arrow").write_bytes(bytes(damaged))
        try:
            _, got = _values(log)
        except ParameterError as exc:
            assert exc.parameter == "LOG" and str(log / "log.arrow") in exc.message, (off, exc)
            refused += 1
            continue
        assert got.shape == expected.shape and np.array_equal(got, expected, equal_nan=True), \
            f"a flip at byte {off} loaded other values without a word"
    (log / "log.arrow").write_bytes(data)
    return refused


def _offsets(log, rng, n_random, n_headers):
    """``n_random`` offsets anywhere, ``n_headers`` in the messages' metadata (schema, each batch's
    header), every one of the first 64 bytes of each message (its lengths) and the file's last 16."""
    size = (log / "log.arrow").stat().st_size
    starts = [0, *_batch_ends(log / "log.arrow")]
    headers = np.concatenate([np.arange(s, min(s + 2400, size)) for s in starts])
    lengths = np.concatenate([np.arange(s, min(s + 64, size)) for s in starts])
    return np.concatenate([rng.integers(0, size, n_random), rng.choice(headers, n_headers, replace=False),
                           lengths, np.arange(size - 16, size)])


def test_every_byte_flip_in_a_closed_log_is_refused_or_harmless(hw_log, tmp_path):
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    info, expected = _values(log)
    assert expected.shape[0] == info["samples"] == 501 and info["log_format"] == 2
    rng = np.random.default_rng(20240522)
    offsets = _offsets(log, rng, 400, 600)
    refused = _flip_all(log, offsets, rng, expected)
    assert refused > 0.5 * len(offsets)  # nearly every byte is a value or a length: most flips are caught


def test_every_byte_flip_in_a_log_left_open_is_refused_or_harmless(hw_log, tmp_path):
    # what a crash leaves: run.json as the run began, the stream cut inside its fourth batch
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    info = json.loads((log / "run.json").read_text())
    for key in ("samples", "log_bytes", "timing", "trip", "stop_errors", "max_missed_fraction"):
        info.pop(key)
    info["status"] = "running"
    (log / "run.json").write_text(json.dumps(info))
    ends = _batch_ends(log / "log.arrow")
    (log / "log.arrow").write_bytes((log / "log.arrow").read_bytes()[: ends[3] + 900])  # 500 samples + a cut batch
    loaded, expected = _values(log)
    assert loaded["truncated"] and expected.shape[0] == 500
    rng = np.random.default_rng(7)
    assert _flip_all(log, _offsets(log, rng, 300, 500), rng, expected) > 0


def test_a_damaged_batch_is_named_and_the_batches_before_it_can_be_read(hw_log, tmp_path, capsys):
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    _, expected = _values(log)
    ends = _batch_ends(log / "log.arrow")
    data = bytearray((log / "log.arrow").read_bytes())
    data[ends[3] - 100] ^= 0x01  # the lowest bit of a value near the end of batch 2 (samples 250..499)
    (log / "log.arrow").write_bytes(bytes(data))
    assert main(["identify", str(log)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err and f"LOG: {log / 'log.arrow'} is damaged: batch 2 (samples 250..499) fails its " \
                                       "checksum" in err
    with pytest.warns(DamagedLogWarning, match="batch 2"):
        info, table = read_log_table(log, damaged="cut")
    assert "batch 2" in info["damaged"] and table.num_rows == 250
    np.testing.assert_array_equal(np.column_stack([c.to_numpy() for c in table.columns]), expected[:250])
    with pytest.raises(ParameterError, match="'refuse' or 'cut'"):
        read_log_table(log, damaged="ignore")


def test_each_batch_carries_the_checksum_of_its_values(hw_log):
    import zlib

    with pa.OSFile(str(hw_log / "log.arrow"), "rb") as f:
        reader = pa.ipc.open_stream(f)
        batch, meta = reader.read_next_batch_with_custom_metadata()
        batch, meta = reader.read_next_batch_with_custom_metadata()  # the first with samples
    by_column = np.concatenate([c.to_numpy() for c in batch.columns])
    assert meta[CHECKSUM_KEY] == b"%08x" % zlib.crc32(by_column.tobytes())


def test_a_closed_log_cut_short_still_loads_its_complete_batches(hw_log, tmp_path):
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    _, expected = _values(log)
    ends = _batch_ends(log / "log.arrow")
    (log / "log.arrow").write_bytes((log / "log.arrow").read_bytes()[: ends[2] + 5000])  # a copy that stopped
    info, got = _values(log)
    assert info["truncated"] and got.shape[0] == 250
    np.testing.assert_array_equal(got, expected[:250])


def test_a_message_length_that_skips_bytes_is_refused(hw_log, tmp_path):
    # the schema's metadata length grown so that the next message starts in the file's last bytes: the
    # schema still parses (a flatbuffer ignores what follows it) and the rest would look like a cut batch
    log = tmp_path / "log"
    shutil.copytree(hw_log, log)
    info = json.loads((log / "run.json").read_text())
    for key in ("samples", "log_bytes"):
        info.pop(key)
    info["status"] = "running"
    (log / "run.json").write_text(json.dumps(info))
    data = bytearray((log / "log.arrow").read_bytes())
    assert data[:4] == b"\xff\xff\xff\xff"  # the continuation marker, then the metadata's length
    length = int.from_bytes(data[4:8], "little")
    skip = (len(data) - 8 - length - 400) // 8 * 8
    data[4:8] = (length + skip).to_bytes(4, "little")
    (log / "log.arrow").write_bytes(bytes(data))
    with pytest.raises(ParameterError, match="its schema message spans"):
        read_log_table(log)
