"""Figures of the shake-table experiment: acceleration histories, response spectra, FRFs.

Plotting only (the results come from :func:`rths.experiments.shake_table.run_specimen`);
Agg canvas through :mod:`rths.analysis.plots`, so no display is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rths.analysis.plots import _figure, save_figure
from rths.identification.frequency_response import h1_estimate

__all__ = ["plot_accelerations", "plot_spectra", "plot_frfs", "plot_identifications", "plot_benchmark"]

_STYLE = {"desired": {"color": "k", "lw": 1.2}, "baseline": {"color": "tab:red", "lw": 0.9},
          "model_based": {"color": "tab:blue", "lw": 0.9}}


def _pair(res, baseline: str, model_based: str):
    return res.runs[baseline], res.runs[model_based]


def plot_accelerations(results: dict, path, *, baseline: str, model_based: str, window_s: float = 6.0) -> Path:
    """Desired and achieved table acceleration of each specimen around the desired peak (left),
    and the tracking errors ``a_m - a_d`` (right)."""
    fig, ax = _figure(len(results), 2, size=(12.0, 2.6 * len(results)))
    for row, (name, res) in enumerate(results.items()):
        b, m = _pair(res, baseline, model_based)
        k = int(np.argmax(np.abs(b.ad)))
        lo = max(0, k - int(window_s / 2 / b.dt))
        sl = slice(lo, min(b.ad.size, m.ad.size, lo + int(window_s / b.dt)))
        t = b.t[sl]
        a, e = ax[row, 0], ax[row, 1]
        a.plot(t, b.ad[sl], label="desired", **_STYLE["desired"])
        for label, run in (("baseline", b), ("model_based", m)):
            nrms = res.metrics[run.controller].get("accel_nrms", np.nan)
            a.plot(t, run.am[sl], label=f"{run.controller} (NRMS {nrms:.1f} %)", **_STYLE[label])
            e.plot(t, run.am[sl] - run.ad[sl], label=run.controller, **_STYLE[label])
        a.set_title(f"{name}: table acceleration")
        e.set_title(f"{name}: error a$_m$ - a$_d$")
        a.set_ylabel("m/s$^2$")
        a.legend(loc="upper right", fontsize=8)
        e.legend(loc="upper right", fontsize=8)
        for axis in (a, e):
            axis.grid(alpha=0.3)
    ax[-1, 0].set_xlabel("time (s)")
    ax[-1, 1].set_xlabel("time (s)")
    return save_figure(fig, path)


def plot_spectra(results: dict, path, *, baseline: str, model_based: str) -> Path:
    """5 %-damped pseudo-acceleration spectra: desired against achieved, per specimen."""
    n = len(results)
    fig, ax = _figure(1, n, size=(4.2 * n, 3.6))
    for col, (name, res) in enumerate(results.items()):
        a = ax[0, col]
        got_b, want = res.metrics[baseline]["_spectra"]
        got_m, _ = res.metrics[model_based]["_spectra"]
        a.loglog(want.periods_s, want.sa, label="desired", **_STYLE["desired"])
        a.loglog(got_b.periods_s, got_b.sa, label=f"{baseline} (max {res.metrics[baseline]['spectrum_max_error']:.1f} %)",
                 **_STYLE["baseline"])
        a.loglog(got_m.periods_s, got_m.sa, "--",
                 label=f"{model_based} (max {res.metrics[model_based]['spectrum_max_error']:.1f} %)",
                 **_STYLE["model_based"])
        a.set_title(f"{name}: PSA, 5 % damping")
        a.set_xlabel("period (s)")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    ax[0, 0].set_ylabel("m/s$^2$")
    return save_figure(fig, path)


def plot_frfs(results: dict, path, *, baseline: str, model_based: str, f_max_hz: float = 30.0) -> Path:
    """Acceleration tracking FRF ``a_m / a_d`` (H1) of both controllers, per specimen."""
    n = len(results)
    fig, ax = _figure(2, n, size=(4.2 * n, 5.2))
    for col, (name, res) in enumerate(results.items()):
        for label, run in zip(("baseline", "model_based"), _pair(res, baseline, model_based)):
            fs = 1.0 / run.dt
            fr = h1_estimate(run.ad, run.am, fs, nperseg=int(min(4 * fs, run.ad.size // 4)),
                             band_hz=(0.2, f_max_hz))
            good = fr.coherence > 0.5
            ax[0, col].semilogx(fr.f_hz[good], fr.magnitude_db()[good], ".", ms=2,
                                label=run.controller, color=_STYLE[label]["color"])
            ph = fr.phase_deg()
            ph -= 360.0 * np.round(ph[0] / 360.0)
            ax[1, col].semilogx(fr.f_hz[good], ph[good], ".", ms=2, color=_STYLE[label]["color"])
        ax[0, col].set_title(f"{name}: a$_m$ / a$_d$")
        ax[0, col].set_ylim(-12, 12)
        ax[1, col].set_ylim(-200, 60)
        ax[1, col].set_xlabel("frequency (Hz)")
        for r in range(2):
            ax[r, col].grid(alpha=0.3, which="both")
        ax[0, col].legend(fontsize=7)
    ax[0, 0].set_ylabel("magnitude (dB)")
    ax[1, 0].set_ylabel("phase (deg)")
    return save_figure(fig, path)


def plot_identifications(results: dict, path, *, f_max_hz: float = 80.0) -> Path:
    """The table identifications: x/u from displacement, from acceleration, combined, and the fit."""
    n = len(results)
    fig, ax = _figure(2, n, size=(4.2 * n, 5.2))
    for col, (name, res) in enumerate(results.items()):
        idn = res.identification
        hx = idn.displacement.band((0.2, f_max_hz))
        ha = idn.acceleration.band((0.2, f_max_hz))
        hc = idn.combined.band((0.2, f_max_hz))
        jw2 = (2j * np.pi * ha.f_hz) ** 2
        fit = idn.model.frequency_response(hc.f_hz)
        a_m, a_p = ax[0, col], ax[1, col]
        a_m.semilogx(hx.f_hz, hx.magnitude_db(), ".", ms=2, color="0.6", label="from x$_m$")
        a_m.semilogx(ha.f_hz, 20 * np.log10(np.abs(ha.response / jw2)), ".", ms=2, color="tab:orange",
                     label="from a$_m$ / (j$\\omega$)$^2$")
        a_m.semilogx(hc.f_hz, 20 * np.log10(np.abs(fit)), "-", color="tab:blue",
                     label=f"fit {idn.model.meta.get('orders')}")
        a_p.semilogx(hc.f_hz, hc.phase_deg(), ".", ms=2, color="0.4")
        a_p.semilogx(hc.f_hz, np.degrees(np.unwrap(np.angle(fit))), "-", color="tab:blue")
        a_m.set_title(f"{name}: x / u")
        a_m.set_ylim(-40, 15)
        a_p.set_xlabel("frequency (Hz)")
        for a in (a_m, a_p):
            a.grid(alpha=0.3, which="both")
        a_m.legend(fontsize=7)
    ax[0, 0].set_ylabel("magnitude (dB)")
    ax[1, 0].set_ylabel("phase (deg)")
    return save_figure(fig, path)


def plot_benchmark(results: dict, stem, *, baseline: str = "displacement-command",
                   model_based: str = "model-based-mm") -> list[Path]:
    """All four figures: ``STEM_accel.png``, ``STEM_spectra.png``, ``STEM_frf.png``, ``STEM_ident.png``."""
    stem = Path(stem)
    if stem.suffix.lower() == ".png":
        stem = stem.with_suffix("")
    kw = {"baseline": baseline, "model_based": model_based}
    return [plot_accelerations(results, f"{stem}_accel.png", **kw),
            plot_spectra(results, f"{stem}_spectra.png", **kw),
            plot_frfs(results, f"{stem}_frf.png", **kw),
            plot_identifications(results, f"{stem}_ident.png")]
