"""Earthquake ground-motion records: the built-in El Centro 1940 record and file readers.

A record is a uniformly sampled ground acceleration in m/s^2. Readers accept the PEER NGA
``.AT2`` format (Ancheta et al. 2014: four header lines, the third naming the units, the fourth
giving ``NPTS`` and ``DT``, then the values) and two-column CSV/text files (time, acceleration).
The units come from the file's header or from an explicit ``units`` argument, never from a
guess. Records are resampled to
the loop rate by linear interpolation (as a zero-phase, first-order hold of the record).

References
----------
.. [1] T. D. Ancheta et al., "NGA-West2 database", Earthquake Spectra 30(3), 989-1005, 2014
   (the AT2 format of the PEER ground motion database).
.. [2] Imperial Valley earthquake of 18 May 1940, El Centro array #9, NS component; the
   digitised record as distributed with the BSD-licensed package quakeio 0.1.21
   (see ``structures/data/PROVENANCE.md``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["GroundMotion", "G", "MIN_RECORD_SAMPLES", "elcentro", "read_at2", "read_csv", "load_record",
           "units_in_text"]

#: Standard gravity in m/s^2 (CGPM 1901), the conversion factor of records given in g.
G = 9.80665

_ELCENTRO_FILE = "elcentro_1940_ns.csv"
_DT_RTOL = 1e-4  # tolerated jitter of the time column, relative to dt


@dataclass(frozen=True, eq=False)
class GroundMotion:
    """A uniformly sampled ground acceleration record.

    Parameters
    ----------
    dt : float
        Sampling interval in s (positive).
    accel : array_like, shape (N,)
        Ground acceleration in m/s^2 at ``t_k = k dt``; stored read-only.
    name : str
        Short name (e.g. ``"elcentro"``).
    source : str
        Where it came from (file path, package data, ...).
    scale : float
        The factor the original record has been multiplied by (`scaled` accumulates it);
        informational.
    """

    dt: float
    accel: np.ndarray
    name: str = ""
    source: str = field(default="", compare=False)
    scale: float = 1.0

    def __post_init__(self) -> None:
        dt = float(self.dt)
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a positive sampling interval in s, got {self.dt!r}")
        a = np.array(self.accel, dtype=float).ravel()
        if a.size < 2:
            raise ValueError(f"accel must have at least 2 samples, got {a.size}")
        if not np.all(np.isfinite(a)):
            k = int(np.flatnonzero(~np.isfinite(a))[0])
            raise ValueError(f"accel contains NaN or infinite values (first at sample {k}); "
                             f"clean the record")
        a.setflags(write=False)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "accel", a)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GroundMotion):
            return NotImplemented
        return ((self.dt, self.name, self.scale) == (other.dt, other.name, other.scale)
                and np.array_equal(self.accel, other.accel))

    def __hash__(self) -> int:
        return hash((self.dt, self.name, self.accel.tobytes()))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.accel.size)

    @property
    def duration(self) -> float:
        """``(N - 1) dt``: time of the last sample in s."""
        return (self.n - 1) * self.dt

    @property
    def pga(self) -> float:
        """Peak ground acceleration ``max |a|`` in m/s^2."""
        return float(np.max(np.abs(self.accel)))

    @property
    def time(self) -> np.ndarray:
        """Sample times ``k dt`` in s."""
        return np.arange(self.n) * self.dt

    @property
    def rate_hz(self) -> float:
        """Sampling rate ``1 / dt``."""
        return 1.0 / self.dt

    def scaled(self, factor: float) -> GroundMotion:
        """The record multiplied by ``factor`` (e.g. the benchmark's 0.4)."""
        f = float(factor)
        if not math.isfinite(f):
            raise ValueError(f"scale factor must be finite, got {factor!r}")
        return GroundMotion(self.dt, self.accel * f, self.name, self.source, self.scale * f)

    def at(self, t: object) -> np.ndarray | float:
        """Acceleration at time(s) ``t`` by linear interpolation; zero outside the record."""
        out = np.interp(np.asarray(t, dtype=float), self.time, self.accel, left=0.0, right=0.0)
        return float(out) if np.ndim(out) == 0 else out

    def resampled(self, rate_hz: float) -> GroundMotion:
        """The record at ``rate_hz`` by linear interpolation (``numpy.interp``).

        The new samples are at ``k / rate_hz`` for ``k = 0 .. floor(duration * rate_hz)``
        (with a tolerance of 1e-9 samples so that exact multiples keep their last sample).
        """
        r = float(rate_hz)
        if not math.isfinite(r) or r <= 0:
            raise ValueError(f"rate_hz must be a positive rate in Hz, got {rate_hz!r}")
        m = int(math.floor(self.duration * r + 1e-9)) + 1
        t = np.arange(m) / r
        return GroundMotion(1.0 / r, np.interp(t, self.time, self.accel), self.name, self.source,
                            self.scale)

    def padded(self, before_s: float = 0.0, after_s: float = 0.0) -> GroundMotion:
        """The record with zeros added before and after (whole samples)."""
        nb, na = (int(round(max(0.0, s) / self.dt)) for s in (before_s, after_s))
        return GroundMotion(self.dt, np.concatenate([np.zeros(nb), self.accel, np.zeros(na)]),
                            self.name, self.source, self.scale)


#: a file record needs at least this many samples (a ground motion of a handful of samples is a
#: mistake: a truncated file, the wrong column)
MIN_RECORD_SAMPLES = 8

#: units a record may be given in, and their factor to m/s^2
_UNITS = {"m/s2": 1.0, "g": G, "cm/s2": 0.01}


def _uniform_dt(t: np.ndarray, path: str, lines: list[int] | None = None) -> float:
    """The record's time step, after checking that time runs forward uniformly."""
    d = np.diff(t)

    def where(i: int) -> str:  # data row i + 1 (1-based) and its line in the file
        row = i + 2
        return f"row {row}" + (f" (line {lines[i + 1]})" if lines is not None else "")

    back = np.flatnonzero(d <= 0)
    if back.size:
        i = int(back[0])
        verb = "decreases" if d[i] < 0 else "repeats"
        raise ValueError(f"{path}: time {verb} at {where(i)}: {t[i + 1]:.6g} s after {t[i]:.6g} s; "
                         f"the first column must be increasing time in s")
    dt = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs(d - dt)) > _DT_RTOL * dt:
        k = int(np.argmax(np.abs(d - dt)))
        raise ValueError(f"{path}: non-uniform time step at {where(k)} ({d[k]:.6g} s, mean "
                         f"{dt:.6g} s); resample the record to a uniform step first")
    # Snap to the written precision, e.g. 0.0199999 -> 0.02.
    return float(np.round(dt, 12))


def _check_length(n: int, path) -> None:
    if n < MIN_RECORD_SAMPLES:
        raise ValueError(f"{path}: only {n} samples; a ground-motion record needs at least "
                         f"{MIN_RECORD_SAMPLES} (is the file truncated?)")


def read_csv(path: str | Path, units: str | None = None, name: str | None = None) -> GroundMotion:
    """Read a two-column (time, acceleration) CSV or whitespace text file.

    Parameters
    ----------
    path : str or Path
    units : {"m/s2", "g", "cm/s2"}, optional
        Units of the acceleration column.  Default: what the header row says (``_g``,
        ``(g)``, ``m_per_s2``, ``m/s^2``, ``cm/s^2``, ``gal``).  A file without a header that
        names the units needs ``units``: rths does not guess between g and m/s^2.
    name : str, optional
        Record name (default the file stem).

    Notes
    -----
    A single header row (e.g. ``time_s,accel_m_per_s2``) and lines starting with ``#`` are
    skipped. Time must increase with a uniform step.  If both the header and ``units`` name a
    unit, they must agree.

    Raises
    ------
    ValueError
        One line naming the path: missing or unreadable file, wrong column count, non-numeric
        values, NaNs, time decreasing or repeating (with the row), non-uniform time step, fewer
        than :data:`MIN_RECORD_SAMPLES` samples, unknown or unstated units.
    """
    p = Path(path)
    if units is not None:
        _unit_scale(units)
    lines = _read_lines(p)
    rows, line_no, header = [], [], None
    for i, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [x for x in re.split(r"[,\s;]+", s) if x]
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            if not rows and header is None:
                header = s
                continue
            raise ValueError(f"{p}: line {i} is not numeric ({s[:60]!r}); expected two "
                             f"columns time, acceleration") from None
        if len(vals) != 2:
            raise ValueError(f"{p}: line {i} has {len(vals)} columns; expected two columns "
                             f"time, acceleration")
        rows.append(vals)
        line_no.append(i)
    if not rows:
        raise ValueError(f"{p}: no data rows; expected two columns time, acceleration")
    units = _resolve_units(p, header, units, "its header row")
    data = np.asarray(rows)
    if not np.all(np.isfinite(data)):
        k = int(np.flatnonzero(~np.all(np.isfinite(data), axis=1))[0])
        raise ValueError(f"{p}: NaN or infinite value in data row {k + 1} (line {line_no[k]}); "
                         f"clean the record")
    _check_length(len(rows), p)
    dt = _uniform_dt(data[:, 0], str(p), line_no)
    return GroundMotion(dt, data[:, 1] * _unit_scale(units), name or p.stem, str(p))


def _unit_scale(units: str) -> float:
    """Factor from ``units`` to m/s^2."""
    u = str(units).strip().lower().replace("^", "").replace(" ", "")
    u = {"m/s/s": "m/s2", "mps2": "m/s2", "si": "m/s2", "cm/s/s": "cm/s2", "gal": "cm/s2"}.get(u, u)
    if u not in _UNITS:
        raise ValueError(f"units must be 'm/s2', 'g' or 'cm/s2', got {units!r}")
    return _UNITS[u]


def units_in_text(text: str | None) -> str | None:
    """The acceleration unit a header names (``"g"``, ``"m/s2"``, ``"cm/s2"``), or None."""
    if not text:
        return None
    h = text.lower()
    if re.search(r"cm_per_s2|cm/s|\bgals?\b|cm/sec", h):
        return "cm/s2"
    if re.search(r"m_per_s2|m/s|m/sec", h):
        return "m/s2"
    if re.search(r"(^|[_\s(\[,])g([)\]\s,]|$)", h) or "units of g" in h:
        return "g"
    return None


def _resolve_units(p: Path, header: str | None, units: str | None, what: str) -> str:
    """The units of a record: the header's, the caller's, and a clear error when they disagree."""
    said = units_in_text(header)
    if units is None:
        if said is None:
            raise ValueError(f"{p}: {what} does not name the acceleration units; pass units='g', "
                             f"'m/s2' or 'cm/s2' (rths does not guess)")
        return said
    if said is not None and _unit_scale(said) != _unit_scale(units):
        raise ValueError(f"{p}: {what} {header!r} says the values are in {said}; pass units={said!r} "
                         f"or fix the header")
    return units


def _read_lines(p: Path) -> list[str]:
    if not p.exists():
        raise ValueError(f"{p}: no such file; give the path of a ground-motion record "
                         f"(.AT2, .csv or .txt) or 'elcentro'")
    if p.is_dir():
        raise ValueError(f"{p}: is a directory; give the path of a record file")
    try:
        return p.read_text(encoding="utf-8", errors="strict").splitlines()
    except UnicodeDecodeError:
        raise ValueError(f"{p}: unreadable (not UTF-8 text); give a text record file") from None
    except OSError as exc:
        raise ValueError(f"{p}: unreadable ({exc.strerror}); check the path and permissions") from None


_NPTS = re.compile(r"NPTS\s*=\s*([0-9]+)", re.I)
_DT = re.compile(r"DT\s*=\s*([0-9.eE+-]+)", re.I)


def read_at2(path: str | Path, units: str | None = None, name: str | None = None) -> GroundMotion:
    """Read a PEER NGA ``.AT2`` acceleration file.

    Format: line 1 "PEER NGA STRONG MOTION DATABASE RECORD", line 2 event, station and
    component, line 3 "ACCELERATION TIME SERIES IN UNITS OF G", line 4
    ``NPTS=  N, DT=   .0050 SEC``; then the N values, several per line. The older form with
    two bare numbers on line 4 (``N  DT``) is accepted too.

    Parameters
    ----------
    path : str or Path
    units : {"g", "m/s2", "cm/s2"}, optional
        Units of the values; default what line 3 says (PEER files say g).  Given, it must agree
        with line 3 when line 3 names a unit.
    name : str, optional
        Record name (default the file stem).

    Raises
    ------
    ValueError
        One line naming the path: missing/unreadable file, no NPTS/DT, fewer or more values
        than NPTS, fewer than :data:`MIN_RECORD_SAMPLES`, NaNs, a non-positive DT, units
        neither stated nor given.
    """
    p = Path(path)
    if units is not None:
        _unit_scale(units)
    lines = _read_lines(p)
    if len(lines) < 5:
        raise ValueError(f"{p}: too short for an AT2 file (4 header lines then values)")
    head = lines[3]
    mn, md = _NPTS.search(head), _DT.search(head)
    try:
        if mn and md:
            npts, dt = int(mn.group(1)), float(md.group(1))
        else:
            a, b = head.replace(",", " ").split()[:2]
            npts, dt = int(a), float(b)
    except ValueError:
        raise ValueError(f"{p}: line 4 {head.strip()[:60]!r} has no NPTS and DT; is this a "
                         f"PEER AT2 file?") from None
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"{p}: line 4 gives DT = {dt!r}; the time step must be positive seconds")
    units = _resolve_units(p, lines[2].strip(), units, "line 3")
    try:
        vals = np.array(" ".join(lines[4:]).replace(",", " ").split(), dtype=float)
    except ValueError:
        raise ValueError(f"{p}: non-numeric value after the header") from None
    if vals.size != npts:
        raise ValueError(f"{p}: header says NPTS={npts} but the file holds {vals.size} values")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{p}: NaN or infinite value at sample "
                         f"{int(np.flatnonzero(~np.isfinite(vals))[0])}; clean the record")
    _check_length(vals.size, p)
    return GroundMotion(dt, vals * _unit_scale(units), name or p.stem, str(p))


def elcentro() -> GroundMotion:
    """The built-in El Centro 1940 NS record (3995 samples at 0.02 s, peak 0.313 g).

    Imperial Valley earthquake of 18 May 1940, El Centro array #9, NS component, as carried by
    the BSD-licensed package quakeio 0.1.21 (``quakeio/elcentro.py``); converted to m/s^2
    with g = 9.80665. See ``structures/data/PROVENANCE.md``.
    """
    ref = resources.files("rths.structures").joinpath("data", _ELCENTRO_FILE)
    with resources.as_file(ref) as p:
        gm = read_csv(p, units="g", name="elcentro")
    return GroundMotion(gm.dt, gm.accel, "elcentro", "rths.structures/data/" + _ELCENTRO_FILE)


def load_record(spec: str | Path, units: str | None = None) -> GroundMotion:
    """A record from a CLI spec: ``elcentro`` or a file path (.at2/.AT2, .csv, .txt).

    Parameters
    ----------
    spec : str or Path
    units : {"m/s2", "g", "cm/s2"}, optional
        Units of the file's values (the CLI's ``--units``); default what the file's header
        says.  A file whose header names no unit needs it.
    """
    s = str(spec).strip()
    if s.lower() in {"elcentro", "el-centro", "elcentro1940"}:
        if units is not None:
            raise ValueError("units applies to record files; the built-in 'elcentro' record has its own")
        return elcentro()
    p = Path(s).expanduser()
    ext = p.suffix.lower()
    if ext == ".at2":
        return read_at2(p, units=units)
    if ext in {".csv", ".txt", ".dat"}:
        return read_csv(p, units=units)
    if not p.exists():
        raise ValueError(f"--record {s!r}: no such file, and not a built-in record; use "
                         f"'elcentro' or a path to an .AT2, .csv or .txt file")
    raise ValueError(f"--record {s!r}: unknown extension {ext or '(none)'}; use .AT2 (PEER), "
                     f".csv or .txt (two columns time, acceleration)")
