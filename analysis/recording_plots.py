"""Figures of a recorded run: tracking, error, hysteresis, tracking frequency response, loop timing.

Computation stays in :mod:`rths.analysis.recording` and :mod:`rths.identification.frequency_response`;
each function here takes the loop's arrays (:func:`rths.analysis.recording.loop_arrays`) or a
site's timing stream and writes one PNG with the helpers of :mod:`rths.analysis.plots`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rths.analysis.plots import _figure, save_figure

__all__ = ["plot_tracking_history", "plot_tracking_error", "plot_hysteresis", "plot_tracking_response",
           "plot_loop_timing", "plot_recording"]


def _where(a: dict) -> str:
    """The lab a figure is about, in a run with several (``experimental.<lab>``)."""
    site = (a.get("sites") or {}).get("experimental", "")
    return f", {site}" if "." in site else ""


def plot_tracking_history(a: dict, path) -> Path:
    """Desired ``x_d`` and measured ``x_m`` displacement against time."""
    fig, ax = _figure(1, size=(9.0, 4.0))
    ax[0, 0].plot(a["t"], 1e3 * a["xd"], label="x_d (numerical site)")
    ax[0, 0].plot(a["t"], 1e3 * a["xm"], lw=0.8, label="x_m (experimental site)")
    ax[0, 0].set_xlabel("time (s)")
    ax[0, 0].set_ylabel("displacement (mm)")
    ax[0, 0].set_title("Tracking" + _where(a))
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_tracking_error(a: dict, path) -> Path:
    """Tracking error ``x_m - x_d`` against time, and against ``x_d`` (a lag shows as an ellipse)."""
    e = a["xm"] - a["xd"]
    fig, ax = _figure(1, 2, size=(10.0, 4.0))
    ax[0, 0].plot(a["t"], 1e3 * e, lw=0.6)
    ax[0, 0].set_xlabel("time (s)")
    ax[0, 0].set_ylabel("x_m - x_d (mm)")
    ax[0, 0].set_title("Tracking error" + _where(a))
    ax[0, 1].plot(1e3 * a["xd"], 1e3 * a["xm"], lw=0.5)
    lim = 1e3 * np.nanmax(np.abs(a["xd"])) if a["xd"].size else 1.0
    ax[0, 1].plot([-lim, lim], [-lim, lim], "k--", lw=0.6)
    ax[0, 1].set_xlabel("x_d (mm)")
    ax[0, 1].set_ylabel("x_m (mm)")
    ax[0, 1].set_title("Synchronisation subspace")
    for a_ in ax[0]:
        a_.grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_hysteresis(a: dict, path) -> Path:
    """Measured force against measured displacement at the experimental site."""
    fig, ax = _figure(1, size=(6.0, 5.0))
    ax[0, 0].plot(1e3 * a["xm"], a["fm"] / 1e3, lw=0.5)
    ax[0, 0].set_xlabel("x_m (mm)")
    ax[0, 0].set_ylabel("f_m (kN)")
    ax[0, 0].set_title("Force-displacement" + _where(a))
    ax[0, 0].grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_tracking_response(a: dict, path, band_hz=(0.1, 30.0)) -> Path:
    """Tracking frequency response ``x_m / x_d`` (H1 estimate, Phillips & Spencer 2011 §6.4)."""
    from rths.identification.frequency_response import equivalent_delay, tracking_response

    fs = 1.0 / a["dt"]
    n = a["xd"].size
    fig, ax = _figure(3, size=(8.0, 8.0))
    try:
        fr = tracking_response(a["xd"], a["xm"], fs, nperseg=int(min(round(fs * 4), max(n // 8, 16))))
        lo, hi = band_hz
        part = fr.band((lo, min(hi, fs / 2)))
        tau = equivalent_delay(part, min_coherence=0.5)
        ax[0, 0].semilogx(part.f_hz, part.magnitude_db(), ".-", ms=3)
        ax[1, 0].semilogx(part.f_hz, part.phase_deg(), ".-", ms=3)
        ax[2, 0].semilogx(part.f_hz, part.coherence, ".-", ms=3)
        ax[0, 0].set_title(f"Tracking x_m / x_d{_where(a)} (equivalent delay {tau * 1e3:.2f} ms, coherence >= 0.5)")
    except ValueError as exc:   # too short or no excitation: say so on the figure
        ax[0, 0].set_title(f"Tracking response not estimable: {exc}")
    ax[0, 0].axhline(0.0, color="k", lw=0.5)
    ax[0, 0].set_ylabel("|x_m/x_d| (dB)")
    ax[1, 0].set_ylabel("phase (deg)")
    ax[2, 0].set_ylabel("coherence")
    ax[2, 0].set_xlabel("frequency (Hz)")
    for a_ in ax[:, 0]:
        a_.grid(True, which="both", alpha=0.3)
    return save_figure(fig, path)


def plot_loop_timing(timings: dict, dt: float, path, verdict: tuple[str, str] | None = None) -> Path:
    """Tick lateness of every site's loop: time series and histogram, one period marked.

    ``timings``: site -> its ``timing`` stream (``k``, ``lateness``, optional ``late``);
    ``verdict``: ``(verdict, why)`` of :func:`rths.analysis.timing.timing_verdict`, in the title.
    """
    fig, ax = _figure(1, 2, size=(11.0, 4.0))
    for site, s in timings.items():
        late = 1e6 * np.asarray(s["lateness"], dtype=float)
        n_late = int(np.sum(s["late"])) if "late" in s else int(np.sum(late > dt * 1e6))
        ax[0, 0].plot(np.asarray(s["k"]) * dt, late, lw=0.5, label=f"{site} ({n_late} late)")
        pos = late[late > 0]
        if pos.size:
            bins = np.logspace(np.log10(max(pos.min(), 0.1)), np.log10(pos.max() * 1.01 + 1e-9), 60)
            ax[0, 1].hist(pos, bins=bins, histtype="step", label=site)
    for a_ in ax[0]:
        a_.grid(True, alpha=0.3)
    ax[0, 0].axhline(dt * 1e6, color="r", lw=0.6, ls="--", label="one period")
    ax[0, 0].set_xlabel("time (s)")
    ax[0, 0].set_ylabel("tick lateness (us)")
    ax[0, 0].set_title("Loop timing" + (f": real time {verdict[0].upper()}" if verdict else ""))
    if verdict:
        fig.suptitle(verdict[1], fontsize=8)
    ax[0, 0].legend(fontsize=8)
    ax[0, 1].axvline(dt * 1e6, color="r", lw=0.6, ls="--")
    ax[0, 1].set_xscale("log")
    ax[0, 1].set_yscale("log")
    ax[0, 1].set_xlabel("tick lateness (us)")
    ax[0, 1].set_ylabel("ticks")
    if timings:
        ax[0, 1].legend(fontsize=8)
    return save_figure(fig, path)


def plot_recording(rec, folder, **loop_kw) -> dict:
    """Every figure of a recorded run into ``folder``; returns name -> PNG path.

    The loop timing figure is drawn when some site recorded a ``timing`` stream.  A run with
    several labs gets the tracking figures of each interface (``tracking.<lab>.png``, ...).
    """
    from rths.analysis.recording import lab_sites, loop_arrays

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    labs = lab_sites(rec) if loop_kw.get("experimental") is None else {}
    out = {}
    # one set of figures per interface when the run had several labs (tracking.A.png, ...)
    variants: dict[str | None, dict] = {lab: {"experimental": site, "actuator": col, "daq_column": 0}
                                        for lab, (site, col) in labs.items()}
    for lab, kw in (variants or {None: {}}).items():
        a = loop_arrays(rec, **{**loop_kw, **kw})
        tag = "" if lab is None else f".{lab}"
        for name, plot in (("tracking", plot_tracking_history), ("error", plot_tracking_error),
                           ("hysteresis", plot_hysteresis), ("tracking_response", plot_tracking_response)):
            out[name + tag] = plot(a, folder / f"{name}{tag}.png")
    timings = {n: s.streams["timing"] for n, s in rec.sites.items() if "timing" in s.streams}
    if timings:
        reports = [s.metadata.get("rths.report", {}) for s in rec.sites.values()]
        verdict = next(((r["timing"], r.get("timing_why", "")) for r in reports if r.get("timing")), None)
        out["timing"] = plot_loop_timing(timings, a["dt"], folder / "timing.png", verdict)
    return out
