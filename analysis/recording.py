"""Reading rths recordings back: per-site arrays by step index, merged sites, recomputed criteria.

A run leaves one MCAP file per site (written by :class:`rths.sites.recording.recorder.Recorder`, topics
``/rths/<site>/<stream>``).  :func:`read_recording` turns a file, or a run directory of them,
into numpy arrays per stream and field, indexed by the step index ``k`` that every message
carries.  A file without its footer (a site killed with -9) is read sequentially and every
complete chunk is recovered; what was recovered and what was lost is listed in
:attr:`SiteRecording.notes`.

:func:`merge_sites` aligns the sites on ``k``; :func:`criteria_from_recording` recomputes the
benchmark criteria (Silva et al. 2020; :func:`rths.analysis.criteria.evaluate`) from the file
alone: the desired displacement from the numerical site's ``trial`` stream, the measured one from
the experimental site's ``daq`` stream, the hybrid and reference responses from the numerical
site's ``response`` stream, the sensor error from the recorded truth when an emulator knew it.

Timing: ``daq`` of step ``k`` is measured at the end of step ``k`` (``t_k+1``), as
:meth:`rths.seams.ExperimentalSite.get_daq` returns it, so the measurement the loop compares
with the trial of step ``k`` is ``daq`` of step ``k - 1`` (and the rest state, zero, at ``k = 0``),
the convention of :mod:`rths.sites.loop.hybrid` and of the benchmark's Simulink model.
"""

from __future__ import annotations

import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SiteRecording", "Recording", "Merged", "read_recording", "read_site", "merge_sites",
           "loop_arrays", "lab_sites", "criteria_from_recording"]


@dataclass
class SiteRecording:
    """One site's MCAP file, read back.

    Attributes
    ----------
    site : str
        Site name (from the ``rths.site`` metadata, or the topics).
    path : Path
    streams : dict
        stream -> field -> array, rows sorted by ``k`` (field ``"k"`` is the int array of step
        indices; list fields are ``(n, width)`` float arrays, ``nan`` where null or absent).
    schemas : dict
        stream -> ``(schema name, schema encoding, message encoding)`` as stored in the file.
    metadata : dict
        metadata record name -> dict of strings (``rths.site``, ``rths.outcome``, ...).
    attachments : dict
        attachment name -> bytes.
    events : list of dict
        ``events`` messages (``foxglove.Log``), in file order.
    log_time_ns : dict
        stream -> int64 array of log times, in the same order as the stream's rows.
    complete : bool
        The file ended with its footer.
    chunks : int
        Chunks read.
    notes : list of str
        What was recovered or lost (truncation, duplicate steps, undecodable messages).
    """

    site: str
    path: Path
    streams: dict = field(default_factory=dict)
    schemas: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    log_time_ns: dict = field(default_factory=dict)
    complete: bool = True
    chunks: int = 0
    notes: list = field(default_factory=list)

    @property
    def dt(self) -> float | None:
        """The site's step (s), from its ``rths.site`` metadata."""
        v = self.metadata.get("rths.site", {}).get("dt")
        return float(v) if v is not None else None

    def stream(self, name: str) -> dict:
        """The arrays of one stream; a clear error naming what the file has if it is absent."""
        if name not in self.streams:
            raise ValueError(f"{self.path}: site {self.site!r} recorded no {name!r} stream "
                             f"(it has: {', '.join(sorted(self.streams)) or 'none'})")
        return self.streams[name]


@dataclass
class Recording:
    """Every site of a run: ``sites`` maps the site name to its :class:`SiteRecording`."""

    sites: dict
    source: Path

    @property
    def notes(self) -> list[str]:
        return [f"{name}: {n}" for name, s in self.sites.items() for n in s.notes]

    def with_stream(self, stream: str) -> list[str]:
        """Names of the sites that recorded ``stream``."""
        return [n for n, s in self.sites.items() if stream in s.streams]


# -- reading one file ---------------------------------------------------------------------------
_MAGIC = b"\x89MCAP0\r\n"


def read_site(path) -> SiteRecording:
    """Read one site's MCAP file, recovering every complete chunk of a truncated one.

    The file is read sequentially (``mcap.stream_reader.StreamReader``), so a missing footer or a
    chunk cut off by a kill is reported in ``notes`` instead of failing the read.
    """
    from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    size = path.stat().st_size
    with open(path, "rb") as f:
        if f.read(8) != _MAGIC:
            raise ValueError(f"{path} is not an MCAP file (no MCAP magic at its start)")
    schemas, channels, raw = {}, {}, {}
    rec = SiteRecording(site="", path=path, complete=False)
    bad = 0

    def take(r):
        nonlocal bad
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, Message):
            raw.setdefault(r.channel_id, []).append((r.log_time, r.data))

    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=False, record_size_limit=1 << 31)
        last_good = 0
        try:
            for r in reader.records:
                if isinstance(r, Chunk):
                    try:
                        for inner in breakup_chunk(r, validate_crc=True):
                            take(inner)
                    except Exception as exc:  # noqa: BLE001 - a corrupt chunk: skip it, keep the others
                        bad += 1
                        rec.notes.append(f"chunk at byte {last_good} unreadable ({exc}); skipped")
                        continue
                    rec.chunks += 1
                elif isinstance(r, Metadata):
                    rec.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, Attachment):
                    rec.attachments[r.name] = bytes(r.data)
                elif isinstance(r, Footer):
                    rec.complete = True
                else:
                    take(r)
                last_good = f.tell()
        except Exception as exc:  # noqa: BLE001 - truncated: the records up to the last complete one are kept
            rec.complete = False   # even past the footer: a file cut in its closing magic is not whole
            rec.notes.append(f"no footer: the file ends inside a record after byte {last_good} of {size} "
                             f"({type(exc).__name__}); {rec.chunks} complete chunks recovered, "
                             f"{size - last_good} bytes after them lost")
    if not rec.complete and not any(n.startswith("no footer") for n in rec.notes):
        rec.notes.append(f"no footer; {rec.chunks} complete chunks recovered")
    site_meta = rec.metadata.get("rths.site", {})
    for cid, msgs in raw.items():
        ch = channels.get(cid)
        if ch is None:
            rec.notes.append(f"{len(msgs)} messages on unknown channel {cid} skipped")
            continue
        parts = ch.topic.strip("/").split("/")
        stream = parts[-1] if len(parts) >= 3 and parts[0] == "rths" else ch.topic
        if not rec.site and len(parts) >= 3:
            rec.site = parts[1]
        sch = schemas.get(ch.schema_id)
        rec.schemas[stream] = (sch.name if sch else "", sch.encoding if sch else "", ch.message_encoding)
        if ch.message_encoding != "json":
            rec.notes.append(f"{ch.topic}: {ch.message_encoding} messages not decoded")
            continue
        decoded, times = [], []
        for log_time, data in msgs:
            try:
                decoded.append(json.loads(data))
                times.append(log_time)
            except ValueError:
                bad += 1
        if stream == "events":
            rec.events = decoded
            rec.log_time_ns[stream] = np.array(times, dtype=np.int64)
            continue
        many = stream in _MANY_PER_STEP
        rec.streams[stream], rec.log_time_ns[stream], dups = _columns(decoded, np.array(times, dtype=np.int64),
                                                                      keep_all=many)
        if dups:
            rec.notes.append(f"{stream}: {dups} repeated step indices (the last of each kept)")
    if bad:
        rec.notes.append(f"{bad} messages could not be decoded")
    rec.site = site_meta.get("site", rec.site or path.stem)
    return rec


#: streams with several messages per step (every CAN frame of a cycle): all of them are kept
_MANY_PER_STEP = ("can", "controller")


def _columns(msgs: list[dict], times: np.ndarray, keep_all: bool = False):
    """Messages -> field arrays sorted by k (the last message of a repeated k wins, unless
    ``keep_all``: then every message, in order within its step)."""
    if not msgs:
        return {"k": np.zeros(0, dtype=np.int64)}, times, 0
    k = np.array([m.get("k", -1) for m in msgs], dtype=np.int64)
    # stable sort by k, then keep the last occurrence of each k
    order = np.argsort(k, kind="stable")
    ks = k[order]
    keep = np.ones(ks.size, dtype=bool)
    if not keep_all:
        keep[:-1] = ks[1:] != ks[:-1]
    idx = order[keep]
    dups = int(ks.size - idx.size)
    names = []
    for m in msgs[:64] + msgs[-64:]:
        for key in m:
            if key not in names:
                names.append(key)
    out = {"k": k[idx]}
    for name in names:
        if name == "k":
            continue
        col = [msgs[i].get(name) for i in idx]
        out[name] = _array(col)
    return out, times[idx], dups


def _array(col: list):
    first = next((v for v in col if v is not None), None)
    if isinstance(first, list):
        width = max(len(v) for v in col if isinstance(v, list))
        a = np.full((len(col), width), np.nan)
        for i, v in enumerate(col):
            if isinstance(v, list):
                a[i, : len(v)] = [np.nan if x is None else x for x in v]
        return a
    if isinstance(first, bool):
        return np.array([bool(v) for v in col])
    if isinstance(first, (int, float)):
        return np.array([np.nan if v is None else v for v in col], dtype=float)
    return np.array(col, dtype=object)


def read_recording(path_or_dir) -> Recording:
    """Read a run: one ``.mcap`` file, or a run directory holding one per site.

    A run directory's ``summary.json``, when it lists ``"sites"`` (site -> file), says which files
    belong to the run; otherwise every ``*.mcap`` in the directory is read.
    """
    p = Path(path_or_dir)
    if p.is_dir():
        files = []
        summary = p / "summary.json"
        if summary.is_file():
            try:
                sites = json.loads(summary.read_text()).get("sites") or {}
            except ValueError as exc:
                raise ValueError(f"{summary} is not valid JSON ({exc})") from None
            files = [p / Path(v if isinstance(v, str) else v.get("path", "")).name for v in sites.values()]
            files = [f for f in files if f.is_file()]
        files = files or sorted(p.glob("*.mcap"))
        if not files:
            raise ValueError(f"run directory {p} holds no .mcap recording")
    elif p.is_file():
        files = [p]
    else:
        raise FileNotFoundError(f"no recording or run directory at {p}")
    sites = {}
    for f in files:
        s = read_site(f)
        name = s.site
        while name in sites:          # two files of the same site name: keep both
            name += "'"
        sites[name] = s
    return Recording(sites=sites, source=p)


# -- merging by step index ----------------------------------------------------------------------

@dataclass
class Merged:
    """Every site's streams on one step axis.

    ``k`` is the sorted union of the step indices; ``columns`` maps ``"<site>/<stream>/<field>"``
    to an array aligned with ``k`` (``nan`` rows where that site did not record the step).
    """

    k: np.ndarray
    dt: float | None
    columns: dict

    def get(self, site: str, stream: str, name: str) -> np.ndarray:
        key = f"{site}/{stream}/{name}"
        if key not in self.columns:
            raise KeyError(f"no column {key!r}; the merge has: {', '.join(sorted(self.columns))}")
        return self.columns[key]


def merge_sites(recording: Recording, streams=None) -> Merged:
    """Align every site's streams on the step index ``k`` (the union of the sites' steps)."""
    ks = [s["k"] for site in recording.sites.values() for name, s in site.streams.items()
          if streams is None or name in streams]
    k = np.unique(np.concatenate(ks)) if ks else np.zeros(0, dtype=np.int64)
    cols = {}
    for sname, site in recording.sites.items():
        for stream, arrs in site.streams.items():
            if streams is not None and stream not in streams:
                continue
            pos = np.searchsorted(k, arrs["k"])
            for name, a in arrs.items():
                if name == "k":
                    continue
                if a.dtype == object or a.dtype == bool:
                    full = np.full((k.size,) + a.shape[1:], None, dtype=object)
                else:
                    full = np.full((k.size,) + a.shape[1:], np.nan)
                full[pos] = a
                cols[f"{sname}/{stream}/{name}"] = full
    dts = [s.dt for s in recording.sites.values() if s.dt]
    return Merged(k=k, dt=dts[0] if dts else None, columns=cols)


# -- the loop's arrays and the criteria ---------------------------------------------------------

def _pick_sites(rec: Recording, numerical: str | None, experimental: str | None) -> tuple[str, str]:
    if numerical is None:   # the site that records the structure's response, else the trial's
        cands = rec.with_stream("response") or rec.with_stream("trial")
        if not cands:
            cut = [f"{name}.mcap ({n})" for name, site in rec.sites.items() for n in site.notes if "footer" in n]
            why = ("; the recordings are cut short: " + "; ".join(cut)) if cut else \
                " (the numerical site records it)"
            raise ValueError(f"{rec.source}: no site recorded a 'trial' stream{why}")
        numerical = cands[0]
    if experimental is None:
        cands = [n for n in rec.with_stream("daq") if n != numerical] or rec.with_stream("daq")
        if not cands:
            raise ValueError(f"{rec.source}: no site recorded a 'daq' stream")
        experimental = cands[0]
    for n in (numerical, experimental):
        if n not in rec.sites:
            raise ValueError(f"no site {n!r} in {rec.source}; it has: {', '.join(rec.sites)}")
    return numerical, experimental


def lab_sites(rec: Recording) -> dict[str, tuple[str, int]]:
    """The labs of a run with several experimental sites: ``{lab: (site, column)}`` from each
    lab's ``rths.site`` metadata (its name and the numerical model's actuator column it drove),
    in column order; empty for a run with one experimental site."""
    out = []
    for name, s in rec.sites.items():
        meta = s.metadata.get("rths.site", {})
        if meta.get("lab"):
            out.append((int(meta.get("columns", "0").split(",")[0]), meta["lab"], name))
    return {lab: (site, col) for col, lab, site in sorted(out)}


def loop_arrays(rec: Recording, *, numerical: str | None = None, experimental: str | None = None,
                actuator: int = 0, daq_column: int | None = None) -> dict:
    """The hybrid loop's arrays over steps ``0..N-1`` as the live run saw them.

    Returns a dict with ``dt``, ``t``, ``xd``, ``xm``, ``fm``, ``x_hybrid``, ``x_reference``
    (or None), ``sensor_error`` and ``true_f`` (None when no truth was recorded), ``u`` (the
    command, when recorded), and ``sites`` (which site each came from).  ``xm[k]`` is the
    measurement at ``t_k``: ``daq`` of step ``k - 1``, zero (rest) at ``k = 0``.  ``actuator`` is
    the numerical site's column, ``daq_column`` the experimental site's (default the same; a
    lab of a multi-site run records its own actuator only: 0).
    """
    daq_column = actuator if daq_column is None else daq_column
    num, exp = _pick_sites(rec, numerical, experimental)
    ns = rec.sites[num]
    trial = ns.stream("trial")
    resp = ns.streams.get("response")
    n = int(trial["k"].size)
    if n == 0:
        raise ValueError(f"site {num!r} recorded no trial")
    if not np.array_equal(trial["k"], np.arange(n)):
        missing = np.setdiff1d(np.arange(trial["k"].max() + 1), trial["k"])
        if missing.size:
            n = int(missing[0])   # the contiguous part from step 0 (a truncated file ends early)
    dt = ns.dt or rec.sites[exp].dt
    if dt is None:
        raise ValueError(f"{ns.path}: no 'rths.site' metadata with the step dt")
    xd = trial["xd"][:n, actuator]
    daq = rec.sites[exp].stream("daq")

    def shifted(name):
        """daq field of step k - 1 at step k; zero at k = 0; nan where not recorded."""
        if name not in daq:
            return None
        out = np.full(n, np.nan)
        out[0] = 0.0
        kk = daq["k"]
        sel = (kk >= 0) & (kk < n - 1)
        out[kk[sel] + 1] = daq[name][sel, daq_column]
        return out

    xm, fm = shifted("xm"), shifted("fm")
    x_true, f_true = shifted("x_true"), shifted("f_true")
    if resp is not None:
        rk = resp["k"]
        n = min(n, int(rk.size))
        if not np.array_equal(rk[:n], np.arange(n)):
            raise ValueError(f"site {num!r}: the response stream does not cover steps 0..{n - 1}")
    out = {"dt": float(dt), "t": np.arange(n) * float(dt), "xd": xd[:n], "xm": xm[:n], "fm": fm[:n],
           "x_hybrid": None if resp is None else resp["x"][:n],
           "x_reference": resp["x_ref"][:n] if resp is not None and "x_ref" in resp else None,
           "sensor_error": None if x_true is None else (xm - x_true)[:n],
           "true_f": None if f_true is None else f_true[:n], "u": None,
           "sites": {"numerical": num, "experimental": exp}, "steps": n}
    cmd_site = next((s for s in (exp, num) if "command" in rec.sites[s].streams), None)
    if cmd_site is not None:
        cmd = rec.sites[cmd_site].streams["command"]
        u = np.full(n, np.nan)
        sel = cmd["k"] < n
        u[cmd["k"][sel]] = cmd["ctrl"][sel, daq_column if cmd_site == exp else actuator]
        out["u"] = u
    return out


def _outcome(rec: Recording) -> tuple[bool, str | None]:
    for s in rec.sites.values():
        o = s.metadata.get("rths.outcome")
        if o and o.get("void", "false").lower() == "true":
            return True, o.get("void_reason") or None
    return False, None


def _reported_floor(rec: Recording, site: str | None = None) -> float | None:
    """``J2_floor`` the experimental site (or ``site``) reported (its ideal actuator through its
    measurement chain)."""
    for name, s in rec.sites.items():
        v = s.metadata.get("rths.report", {}).get("J2_floor")
        if v and site in (None, name):
            return float(v)
    return None


def criteria_from_recording(rec: Recording | str | Path, *, numerical: str | None = None,
                            experimental: str | None = None, actuator: int = 0, _daq_column: int | None = None) -> dict:
    """Recompute the benchmark criteria of a run from its recording alone.

    Parameters
    ----------
    rec : Recording or path
        The run (a file or a run directory, read with :func:`read_recording`).
    numerical, experimental : str, optional
        Site names (default: the site with a ``response`` stream, and a site with ``daq``).
    actuator : int
        Which actuator's tracking J1-J3 describe.

    A run with several labs (each lab's file names its lab and column) gives each interface's
    criteria and the whole test's (:func:`rths.analysis.criteria.combine_interfaces`), as the
    live summary does.

    Returns
    -------
    dict
        What :func:`rths.experiments.vrths.run_case` reports: ``J1``-``J9`` (J1 in ms, the others in
        percent; Silva et al. 2020 as the benchmark's released code numbers them), ``J2_floor``
        when the truth was recorded, any further criterion :func:`rths.analysis.criteria.evaluate`
        computes from the truth, ``peak_force_N`` and ``void`` (criteria None when void).  Without
        a recorded reference response (a tracking test) only J1-J3 (and ``J2_floor``).
    """
    from rths.analysis.criteria import combine_interfaces, evaluate, nrms, peak_error, tracking_delay

    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    labs = lab_sites(rec) if experimental is None else {}
    if labs:   # several labs: each interface's criteria, and the whole test's from them
        return combine_interfaces({lab: criteria_from_recording(rec, numerical=numerical, experimental=site,
                                                                actuator=col, _daq_column=0)
                                   for lab, (site, col) in labs.items()})
    a = loop_arrays(rec, numerical=numerical, experimental=experimental, actuator=actuator, daq_column=_daq_column)
    void, reason = _outcome(rec)
    structural = a["x_reference"] is not None
    if void:
        crit = dict.fromkeys(("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9", "J2_floor"))
    elif not structural:   # a tracking test, or no reference recorded: the tracking criteria only
        if np.isnan(a["xm"]).any():
            raise ValueError(f"the experimental site's daq misses {int(np.isnan(a['xm']).sum())} of the "
                             f"{a['steps']} steps: the criteria need every step")
        e = a["xm"] - a["xd"]
        crit = {"J1": tracking_delay(a["xd"], a["xm"], a["dt"]) * 1e3, "J2": nrms(e, a["xd"]),
                "J3": peak_error(e, a["xd"])}
        if a["sensor_error"] is not None:
            crit["J2_floor"] = nrms(a["sensor_error"], a["xd"])
    else:
        if np.isnan(a["xm"]).any():
            missing = int(np.isnan(a["xm"]).sum())
            raise ValueError(f"the experimental site's daq misses {missing} of the {a['steps']} steps "
                             "(a truncated recording?): the criteria need every step")
        kwargs = {}
        params = inspect.signature(evaluate).parameters
        if a["sensor_error"] is not None:
            kwargs["sensor_error"] = a["sensor_error"]
            x_true = a["xm"] - a["sensor_error"]
            for name in ("x_true", "true_x", "xm_true"):   # newer evaluate() takes the truth itself
                if name in params:
                    kwargs[name] = x_true
        crit = evaluate(a["dt"], a["xd"], a["xm"], a["x_hybrid"], a["x_reference"], **kwargs)
    if crit.get("J2_floor") is None:   # behind a CAN wire the lab computed the floor from its noise
        floor = _reported_floor(rec, experimental if _daq_column is not None else None)
        if floor is not None:
            crit["J2_floor"] = floor
    f = a["true_f"] if a["true_f"] is not None else a["fm"]
    crit["peak_force_N"] = float(np.nanmax(np.abs(f))) if f.size else 0.0
    crit["void"] = void
    if void:
        crit["void_reason"] = reason
    return crit
