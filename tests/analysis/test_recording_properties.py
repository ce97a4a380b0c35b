"""Property-based tests (hypothesis) of MCAP reading: a recording cut short anywhere, or with bytes
flipped anywhere, never crashes the reader; it recovers what is intact (with a note) or fails with
one clear error (ValueError naming the file)."""

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rths.analysis.recording import read_site
from rths.sites.recording.recorder import Recorder

STEPS = 600


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("rec") / "site.mcap"
    rec = Recorder(path, "experimental", dt=1e-3, flush_interval=0.01)
    for k in range(STEPS):
        rec.log_trial(k, k * 1e-3, 1e-3 * k, 0.0, 0.0)
        rec.log_daq(k, (k + 1) * 1e-3, 1e-3 * k, 10.0 * k)
        if k % 100 == 0:
            import time

            time.sleep(0.02)   # several chunks
    rec.close()
    return path.read_bytes()


def _read(tmp_path: Path, data: bytes):
    path = tmp_path / "mutated.mcap"
    path.write_bytes(data)
    try:
        return read_site(path)
    except ValueError as exc:     # the one accepted failure: a clear message naming the file
        assert str(path) in str(exc)
        return None


SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(cut=st.floats(0.0, 1.0))
def test_a_truncated_recording_keeps_its_complete_chunks(tmp_path, recording, cut):
    data = recording[: int(cut * len(recording))]
    rec = _read(tmp_path, data)
    if rec is None:   # too short to hold even the magic
        assert len(data) < 8
        return
    daq = rec.streams.get("daq")
    if daq is not None:   # what was recovered is a prefix of what was written, in order
        k = daq["k"]
        assert list(k) == list(range(k.size)) and k.size <= STEPS
        assert abs(daq["fm"][-1, 0] - 10.0 * k[-1]) < 1e-9
    if len(data) < len(recording):
        assert not rec.complete and rec.notes


@SETTINGS
@given(where=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), min_size=1, max_size=8))
def test_flipped_bytes_never_crash_the_reader(tmp_path, recording, where):
    data = bytearray(recording)
    for pos, xor in where:
        i = min(len(data) - 1, int(pos * len(data)))
        data[i] ^= xor
    rec = _read(tmp_path, bytes(data))
    if rec is not None and "daq" in rec.streams:
        assert rec.streams["daq"]["k"].size <= STEPS


def test_a_recording_cut_in_its_closing_magic_is_not_complete(tmp_path, recording):
    """Hypothesis found it: the footer read whole, the last bytes (the closing magic) missing."""
    rec = _read(tmp_path, recording[:-1])
    assert rec is not None and not rec.complete and rec.notes
    assert rec.streams["daq"]["k"].size == STEPS   # every message is still there
