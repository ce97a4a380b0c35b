"""Ground-motion records: built-in El Centro, AT2 and CSV readers, scaling and resampling."""

from pathlib import Path

import numpy as np
import pytest

from rths.structures.ground_motion import G, GroundMotion, elcentro, load_record, read_at2, read_csv

QUAKEIO_PEAK_G = 0.3128806  # max |a| in quakeio 0.1.21's elcentro.py


def test_builtin_elcentro():
    gm = elcentro()
    assert gm.n == 3995 and gm.dt == 0.02
    assert gm.duration == pytest.approx(79.88)
    assert gm.pga == pytest.approx(QUAKEIO_PEAK_G * 9.80665, rel=1e-12)
    assert gm.pga / G == pytest.approx(0.313, abs=5e-4)
    # first and last values of quakeio/elcentro.py, in g
    assert gm.accel[0] == pytest.approx(-0.00640318 * G)
    assert gm.accel[-1] == pytest.approx(0.00012536 * G)
    assert gm.name == "elcentro" and "elcentro_1940_ns" in gm.source


def test_builtin_elcentro_is_package_data():
    import rths.structures as pkg
    data = Path(pkg.__file__).parent / "data"
    assert (data / "elcentro_1940_ns.csv").is_file()
    prov = (data / "PROVENANCE.md").read_text()
    for word in ("quakeio", "0.1.21", "BSD", "1940", "NS"):
        assert word in prov


def test_scaled_and_time():
    gm = GroundMotion(0.5, [0.0, 1.0, -2.0], "x")
    s = gm.scaled(0.4)
    np.testing.assert_allclose(s.accel, [0.0, 0.4, -0.8])
    assert s.pga == pytest.approx(0.8) and gm.pga == 2.0
    np.testing.assert_allclose(gm.time, [0.0, 0.5, 1.0])
    assert gm.duration == 1.0


def test_resampled_against_numpy_interp_at_known_times():
    gm = elcentro()
    r = gm.resampled(4096)
    assert r.dt == 1 / 4096
    assert r.n == int(np.floor(79.88 * 4096 + 1e-9)) + 1
    t = np.array([0.0, 0.01, 1.234, 40.0005, 79.88])
    k = np.round(t * 4096).astype(int)
    t_k = k / 4096
    np.testing.assert_allclose(r.accel[k], np.interp(t_k, gm.time, gm.accel), rtol=1e-13)
    # midpoint between two record samples is their mean (linear interpolation)
    i = 100
    assert r.at((i + 0.5) * 0.02) == pytest.approx(0.5 * (gm.accel[i] + gm.accel[i + 1]))
    # every 0.5 s the two grids coincide: the record's own sample is kept
    np.testing.assert_allclose(r.accel[::2048][:20], gm.accel[::25][:20], rtol=1e-12)


def test_at_outside_is_zero():
    gm = GroundMotion(1.0, [1.0, 3.0])
    assert gm.at(0.5) == 2.0
    np.testing.assert_array_equal(gm.at([-1.0, 5.0]), [0.0, 0.0])


def _write_at2(path, values, dt, per_line=5):
    lines = ["PEER NGA STRONG MOTION DATABASE RECORD",
             "Test event, 1 Jan 2000, Some station, 90",
             "ACCELERATION TIME SERIES IN UNITS OF G",
             f"NPTS=  {len(values)}, DT=   {dt:.4f} SEC"]
    for i in range(0, len(values), per_line):
        lines.append("  ".join(f"{v: .7E}" for v in values[i:i + per_line]))
    path.write_text("\n".join(lines) + "\n")


def test_at2_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    vals = rng.normal(0, 0.1, 23)
    p = tmp_path / "RSN1_TEST.AT2"
    _write_at2(p, vals, 0.005)
    gm = read_at2(p)
    assert gm.dt == 0.005 and gm.n == 23 and gm.name == "RSN1_TEST"
    np.testing.assert_allclose(gm.accel, vals * 9.80665, rtol=1e-7)
    assert load_record(str(p)).n == 23
    q = tmp_path / "lower.at2"
    _write_at2(q, vals, 0.01)
    assert load_record(q).dt == 0.01


def test_at2_bad_files(tmp_path):
    p = tmp_path / "short.AT2"
    _write_at2(p, [0.1, 0.2, 0.3], 0.01)
    text = p.read_text().replace("NPTS=  3", "NPTS=  4")
    p.write_text(text)
    with pytest.raises(ValueError, match=r"short\.AT2.*NPTS=4 but the file holds 3"):
        read_at2(p)
    p.write_text(text.replace("NPTS=  4, DT=   0.0100 SEC", "garbage"))
    with pytest.raises(ValueError, match=r"short\.AT2.*no NPTS and DT"):
        read_at2(p)
    _write_at2(p, [0.1, float("nan"), 0.3], 0.01)
    with pytest.raises(ValueError, match=r"short\.AT2.*NaN"):
        read_at2(p)


def _rows(n=10, dt=0.01, f=lambda t: np.sin(7 * t)):
    t = np.arange(n) * dt
    return t, f(t)


def test_csv_with_header_and_units(tmp_path):
    t, a = _rows()
    p = tmp_path / "rec.csv"
    p.write_text("time_s,accel_m_per_s2\n" + "".join(f"{ti:.2f},{ai:.17g}\n" for ti, ai in zip(t, a)))
    gm = read_csv(p)
    assert gm.dt == 0.01 and gm.n == 10
    np.testing.assert_allclose(gm.accel, a)
    # a header in g is read as g, by read_csv and by load_record alike
    q = tmp_path / "rec_g.txt"
    q.write_text("# a comment\ntime accel_g\n" + "".join(f"{ti:.2f} {ai:.17g}\n" for ti, ai in zip(t, a)))
    np.testing.assert_allclose(read_csv(q).accel, a * G)
    np.testing.assert_allclose(load_record(q).accel, a * G)
    gal = tmp_path / "rec_gal.csv"
    gal.write_text("t (s), a (cm/s^2)\n" + "".join(f"{ti:.2f},{ai:.17g}\n" for ti, ai in zip(t, a)))
    np.testing.assert_allclose(read_csv(gal).accel, a / 100)
    with pytest.raises(ValueError, match="says the values are in m/s2"):
        read_csv(p, units="g")
    with pytest.raises(ValueError, match="units must be"):
        read_csv(p, units="furlongs")


def test_csv_without_a_unit_needs_explicit_units(tmp_path):
    """No header: rths does not guess between g and m/s^2; units= (the CLI's --units) chooses."""
    t, a = _rows()
    p = tmp_path / "bare.csv"
    p.write_text("".join(f"{ti:.2f},{ai:.17g}\n" for ti, ai in zip(t, a)))
    with pytest.raises(ValueError, match=r"bare\.csv: .*does not name the acceleration units; pass units="):
        load_record(p)
    np.testing.assert_allclose(load_record(p, units="g").accel, a * G)
    np.testing.assert_allclose(read_csv(p, units="m/s2").accel, a)


def test_at2_units_come_from_line_3_or_the_argument(tmp_path):
    vals = np.linspace(-0.1, 0.1, 12)
    p = tmp_path / "CMS.AT2"
    _write_at2(p, vals, 0.01)
    p.write_text(p.read_text().replace("IN UNITS OF G", "IN UNITS OF CM/S/S"))
    np.testing.assert_allclose(read_at2(p).accel, vals / 100)
    with pytest.raises(ValueError, match=r"CMS\.AT2: line 3 .* says the values are in cm/s2"):
        read_at2(p, units="g")
    p.write_text(p.read_text().replace("IN UNITS OF CM/S/S", "TIME SERIES"))
    with pytest.raises(ValueError, match=r"CMS\.AT2: line 3 does not name the acceleration units"):
        read_at2(p)
    np.testing.assert_allclose(load_record(p, units="m/s2").accel, vals)


def _csv(rows):
    return "t,a\n" + "".join(f"{t},{a}\n" for t, a in rows)


_GOOD = [(round(0.01 * i, 2), i) for i in range(10)]


@pytest.mark.parametrize("rows, match", [
    (_GOOD[:9] + [(0.10, 9)], r"non-uniform time step at row 10 \(line 11\) \(0.02 s"),
    (_GOOD[:5] + [(0.03, 5)] + _GOOD[6:], r"time decreases at row 6 \(line 7\): 0.03 s after 0.04 s"),
    (_GOOD[:5] + [(0.04, 5)] + _GOOD[6:], r"time repeats at row 6"),
    (_GOOD[:2] + [(0.02, "nan")] + _GOOD[3:], r"NaN or infinite value in data row 3 \(line 4\)"),
    (_GOOD[:3], r"only 3 samples; a ground-motion record needs at least 8"),
])
def test_csv_bad_records_are_one_line_naming_the_file(tmp_path, rows, match):
    p = tmp_path / "bad.csv"
    p.write_text(_csv(rows))
    with pytest.raises(ValueError, match=match) as e:
        read_csv(p, units="m/s2")
    assert str(e.value).startswith(str(p)) and "\n" not in str(e.value)


@pytest.mark.parametrize("content, match", [
    ("t,a\n0,0\n0.01,1,5\n", "3 columns"),
    ("t,a\n0,0\n0.01,x\n", "not numeric"),
    ("t,a\n", "no data rows"),
])
def test_csv_bad_files_name_the_path(tmp_path, content, match):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(ValueError, match=match) as e:
        read_csv(p, units="m/s2")
    assert str(p) in str(e.value)


def test_short_at2_is_rejected(tmp_path):
    p = tmp_path / "tiny.AT2"
    _write_at2(p, [0.1, 0.2, 0.3], 0.01)
    with pytest.raises(ValueError, match=r"tiny\.AT2: only 3 samples"):
        read_at2(p)


def test_load_record_errors(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(ValueError, match=r"nope\.csv: no such file"):
        load_record(str(missing))
    with pytest.raises(ValueError, match="not a built-in record"):
        load_record("kobe")
    other = tmp_path / "rec.mat"
    other.write_bytes(b"\x00\x01")
    with pytest.raises(ValueError, match="unknown extension .mat"):
        load_record(other)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ValueError, match=r"bin\.csv: unreadable"):
        load_record(binary)
    assert load_record("elcentro").n == 3995


def test_groundmotion_validation():
    with pytest.raises(ValueError, match="dt must be a positive"):
        GroundMotion(0.0, [0.0, 1.0])
    with pytest.raises(ValueError, match="accel contains NaN"):
        GroundMotion(0.01, [0.0, np.nan])
    with pytest.raises(ValueError, match="rate_hz must be a positive"):
        GroundMotion(0.01, [0.0, 1.0]).resampled(-1)


@pytest.mark.parametrize("name, n, dt, pga", [("elcentro", 2060, 0.02, 3.135),
                                              ("kobe", 5095, 0.01, 6.330),
                                              ("morganhill", 7995, 0.005, 2.389)])
def test_benchmark_records_load(shared_data, name, n, dt, pga):
    gm = load_record(shared_data("vrths-benchmark", f"{name}.csv"))
    assert gm.n == n and gm.dt == pytest.approx(dt, rel=1e-12)
    assert gm.pga == pytest.approx(pga, abs=5e-4)
    # padded with 5 s of zeros at each end (Silva et al. 2020)
    k = int(round(5.0 / dt))
    assert not np.any(gm.accel[: k - 1]) and not np.any(gm.accel[-(k - 1):])


def test_scale_is_tracked_and_equality():
    gm = elcentro()
    s = gm.scaled(0.4).scaled(0.5)
    assert s.scale == pytest.approx(0.2) and s.name == "elcentro"
    assert s.resampled(100).scale == pytest.approx(0.2)
    assert gm == elcentro() and gm != s
    np.testing.assert_allclose(s.accel, 0.2 * gm.accel, rtol=1e-15)
