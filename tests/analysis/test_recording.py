"""Recordings read back: criteria recomputed from the files equal the live run's, sites merge by
step index, the tracking-only criteria against closed forms, truncated files."""

import json

import numpy as np
import pytest

from rths.analysis.recording import criteria_from_recording, loop_arrays, merge_sites, read_recording, read_site
from rths.sites.recording.recorder import Recorder, record_run
from rths.structures.ground_motion import GroundMotion, elcentro


@pytest.fixture(scope="module")
def short_case():
    """Benchmark case 1, pi-lead, the first 8 s of the built-in El Centro x0.4, at 1024 Hz."""
    from rths.experiments.vrths import run_case

    g = elcentro()
    record = GroundMotion(dt=g.dt, accel=g.accel[:400], name="elcentro-8s").scaled(0.4)
    return run_case(1, "pi-lead", record, rate_hz=1024)


def test_criteria_from_one_recorded_file_equal_the_live_ones(tmp_path, short_case):
    res = short_case
    with Recorder(tmp_path / "local.mcap", "local", dt=res.run.dt) as rec:
        record_run(rec, res.run, res.x_reference)
    assert rec.dropped == 0
    again = criteria_from_recording(tmp_path / "local.mcap")
    assert set(again) == set(res.criteria)
    for key, live in res.criteria.items():
        if isinstance(live, float):
            assert again[key] == pytest.approx(live, rel=1e-9, abs=1e-12), key
        else:
            assert again[key] == live, key


def _two_sites(folder, res, summary=True):
    num = Recorder(folder / "numerical.mcap", "numerical", dt=res.run.dt, streams=("trial", "response"))
    exp = Recorder(folder / "experimental.mcap", "experimental", dt=res.run.dt,
                   streams=("trial", "command", "daq", "events"))
    for r in (num, exp):   # each keeps only its own streams (the other's logs are not written)
        record_run(r, res.run, res.x_reference, outcome=r is num)
        r.close()
    if summary:
        (folder / "summary.json").write_text(json.dumps(
            {"criteria": res.criteria, "sites": {"numerical": "numerical.mcap", "experimental": "experimental.mcap"}}))
    return num, exp


def test_a_run_directory_of_two_sites_merges_by_step_and_gives_the_live_criteria(tmp_path, short_case):
    res = short_case
    _two_sites(tmp_path, res)
    rec = read_recording(tmp_path)
    assert set(rec.sites) == {"numerical", "experimental"}
    assert rec.notes == []
    merged = merge_sites(rec)
    n = res.run.steps
    assert np.array_equal(merged.k, np.arange(n))
    assert np.array_equal(merged.get("numerical", "trial", "xd")[:, 0], res.run.xd)
    daq_xm = merged.get("experimental", "daq", "xm")[:, 0]
    assert np.array_equal(daq_xm[:-1], res.run.xm[1:]) and np.isnan(daq_xm[-1])  # daq k = end of step k
    a = loop_arrays(rec)
    assert a["sites"] == {"numerical": "numerical", "experimental": "experimental"}
    assert np.array_equal(a["xm"], res.run.xm) and np.array_equal(a["x_hybrid"], res.run.x_hybrid)
    again = criteria_from_recording(rec)
    for key in ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9", "J2_floor", "peak_force_N"):
        assert again[key] == pytest.approx(res.criteria[key], rel=1e-9, abs=1e-12), key


def test_only_the_files_the_summary_names_are_read(tmp_path, short_case):
    _two_sites(tmp_path, short_case)
    (tmp_path / "stray.mcap").write_bytes(b"not an mcap file")
    assert set(read_recording(tmp_path).sites) == {"numerical", "experimental"}
    (tmp_path / "summary.json").unlink()
    with pytest.raises(ValueError, match="not an MCAP file"):   # without a summary every .mcap is read
        read_recording(tmp_path)


def test_a_void_run_reports_void_and_no_criteria(tmp_path, short_case):
    from rths.experiments.vrths import run_case

    g = elcentro()
    res = run_case(1, "none", GroundMotion(dt=g.dt, accel=g.accel[:400]).scaled(0.4), rate_hz=1024)
    assert res.void
    with Recorder(tmp_path / "v.mcap", "local", dt=res.run.dt) as rec:
        record_run(rec, res.run, res.x_reference)
    again = criteria_from_recording(tmp_path / "v.mcap")
    assert again["void"] is True and again["J2"] is None
    assert again["void_reason"] == res.run.void_reason
    assert again["peak_force_N"] == pytest.approx(res.criteria["peak_force_N"], rel=1e-12)


def test_tracking_criteria_of_a_pure_delay_match_the_closed_form(tmp_path):
    """x_m = x_d delayed by d samples: J1 = d dt, and J2 = 2 sin(pi f tau) for a sinusoid
    (Silva et al. 2020's NRMS of a delay); J3 = the same peak ratio, 2 |sin(pi f tau)|."""
    dt, f, d = 1 / 1024, 2.0, 5
    n = 1024 * 8
    xd = 1e-3 * np.sin(2 * np.pi * f * dt * np.arange(n))
    xm_loop = 1e-3 * np.sin(2 * np.pi * f * dt * (np.arange(n) - d))
    with Recorder(tmp_path / "t.mcap", "exp", dt=dt) as rec:
        for k in range(n):
            rec.log_trial(k, k * dt, xd[k])
            if k + 1 < n:
                rec.log_daq(k, (k + 1) * dt, xm_loop[k + 1], 0.0)
    # step 0 of the loop is the rest state (x_m = 0), so take the delayed sine's value there too
    crit = criteria_from_recording(tmp_path / "t.mcap")
    tau = d * dt
    assert crit["J1"] == pytest.approx(tau * 1e3)
    assert crit["J2"] == pytest.approx(200 * np.sin(np.pi * f * tau), rel=2e-3)
    assert crit["J3"] == pytest.approx(200 * np.sin(np.pi * f * tau), rel=2e-3)
    assert set(crit) == {"J1", "J2", "J3", "peak_force_N", "void"}


def test_a_truncated_file_keeps_its_complete_chunks_and_says_what_was_lost(tmp_path):
    path = tmp_path / "a.mcap"
    rec = Recorder(path, "num", dt=1e-3, flush_interval=0.02)
    for k in range(3000):
        rec.log_trial(k, k * 1e-3, 1e-6 * k)
        if k % 300 == 299:          # let the writer cut chunks
            import time
            time.sleep(0.05)
    rec.close()
    whole = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) * 2 // 3])
    s = read_site(cut)
    assert not s.complete and s.chunks >= 2
    note = next(n for n in s.notes if n.startswith("no footer"))
    assert "bytes after them lost" in note
    k = s.streams["trial"]["k"]
    assert 0 < k.size < 3000 and np.array_equal(k, np.arange(k.size))
    assert np.array_equal(s.streams["trial"]["xd"][:, 0], 1e-6 * k)


def test_missing_streams_are_named(tmp_path):
    with Recorder(tmp_path / "a.mcap", "exp", dt=1e-3) as rec:
        rec.log_daq(0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="trial"):
        criteria_from_recording(tmp_path / "a.mcap")
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "nothing-here")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no .mcap"):
        read_recording(empty)
