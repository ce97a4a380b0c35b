"""Figures: identification fits, tracking tests, frequency-response comparisons.

Plotting is kept apart from computation (the python-control convention): every function takes
results already computed elsewhere and writes one PNG.  Matplotlib is used through its
object-oriented API with the Agg canvas, so no global backend is set and no display is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_identification", "plot_tracking", "plot_frequency_responses", "save_figure"]


def _figure(rows: int, cols: int = 1, size=(8.0, 7.0)):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, constrained_layout=True)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def save_figure(fig, path) -> Path:
    """Write ``fig`` as PNG (Agg canvas) and return the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = Path(path)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


def plot_identification(result, path, *, f_max_hz: float | None = None) -> Path:
    """Measured H1 estimate against the fitted model: magnitude, phase and coherence.

    Parameters
    ----------
    result : rths.identification.siso.IdentificationResult
    path : str or Path
        PNG file to write.
    f_max_hz : float, optional
        Upper frequency of the plot (default: the excitation band).
    """
    data = result.displacement
    model = result.model
    hi = f_max_hz or float(model.meta.get("band_hz", [0, data.f_hz[-1]])[1])
    part = data.band((data.f_hz[0], hi))
    f = part.f_hz
    fit = model.frequency_response(f)
    fig, ax = _figure(3)
    a_mag, a_ph, a_coh = ax[0, 0], ax[1, 0], ax[2, 0]
    a_mag.semilogx(f, part.magnitude_db(), ".", ms=3, label="H1 estimate (x_m / u)")
    a_mag.semilogx(f, 20 * np.log10(np.abs(fit)), "-", label=f"fit {model.meta.get('orders', '')}")
    if result.force is not None and model.specimen:
        fpart = result.force.band((data.f_hz[0], hi))
        k = model.specimen["k"]
        a_mag.semilogx(fpart.f_hz, fpart.magnitude_db() - 20 * np.log10(k), ".", ms=2,
                       label="H1 estimate (f_m / u) / k")
        a_mag.semilogx(f, 20 * np.log10(np.abs(model.force_frequency_response(f)) / k), "-",
                       label="force model / k")
    lo_b, hi_b = model.band_hz
    for a in (a_mag, a_ph, a_coh):
        a.axvspan(lo_b, hi_b, color="0.92", zorder=0)
        a.grid(True, which="both", alpha=0.3)
    a_mag.set_ylabel("magnitude (dB)")
    a_mag.legend(fontsize=8)
    a_mag.set_title("Transfer-system identification (shaded: fit band)")
    a_ph.semilogx(f, part.phase_deg(), ".", ms=3)
    a_ph.semilogx(f, np.degrees(np.unwrap(np.angle(fit))), "-")
    a_ph.set_ylabel("phase (deg)")
    a_coh.semilogx(f, part.coherence, ".", ms=3)
    a_coh.set_ylim(0, 1.05)
    a_coh.set_ylabel("coherence")
    a_coh.set_xlabel("frequency (Hz)")
    return save_figure(fig, path)


def plot_tracking(t, xd, xm, fr, path, *, title: str = "Tracking test", band_hz=None) -> Path:
    """Time history of ``x_d``, ``x_m`` and the error, and the tracking response ``x_m / x_d``.

    Parameters
    ----------
    t, xd, xm : array_like
        Time (s) and desired/measured displacement (m).
    fr : rths.identification.frequency_response.FrequencyResponse
        Tracking response ``x_m / x_d``.
    path : str or Path
        PNG file to write.
    """
    t, xd, xm = (np.asarray(v, dtype=float) for v in (t, xd, xm))
    fig, ax = _figure(4, size=(8.0, 9.0))
    ax[0, 0].plot(t, 1e3 * xd, label="x_d")
    ax[0, 0].plot(t, 1e3 * xm, label="x_m", lw=0.8)
    ax[0, 0].set_ylabel("displacement (mm)")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_title(title)
    ax[1, 0].plot(t, 1e3 * (xm - xd), lw=0.6)
    ax[1, 0].set_ylabel("x_m - x_d (mm)")
    ax[1, 0].set_xlabel("time (s)")
    part = fr.band(band_hz) if band_hz is not None else fr
    ax[2, 0].plot(part.f_hz, part.magnitude_db(), ".-", ms=3)
    ax[2, 0].axhline(0.0, color="k", lw=0.5)
    ax[2, 0].set_ylabel("|x_m/x_d| (dB)")
    ax[3, 0].plot(part.f_hz, part.phase_deg(), ".-", ms=3)
    ax[3, 0].axhline(0.0, color="k", lw=0.5)
    ax[3, 0].set_ylabel("phase (deg)")
    ax[3, 0].set_xlabel("frequency (Hz)")
    for a in ax[:, 0]:
        a.grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_frequency_responses(curves: dict, path, *, title: str = "", f_lines=(),
                             magnitude_ylabel: str = "magnitude (dB)") -> Path:
    """Several frequency responses on one magnitude/phase figure.

    Parameters
    ----------
    curves : dict
        label -> (f_hz, complex response).
    f_lines : sequence of float
        Frequencies to mark with vertical lines (e.g. structural modes).
    """
    fig, ax = _figure(2)
    for label, (f, h) in curves.items():
        f = np.asarray(f, dtype=float)
        h = np.asarray(h)
        ax[0, 0].semilogx(f, 20 * np.log10(np.abs(h)), label=label)
        ax[1, 0].semilogx(f, np.degrees(np.unwrap(np.angle(h))), label=label)
    for fl in f_lines:
        for a in ax[:, 0]:
            a.axvline(fl, color="0.6", lw=0.6, ls="--")
    ax[0, 0].set_ylabel(magnitude_ylabel)
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_title(title)
    ax[1, 0].set_ylabel("phase (deg)")
    ax[1, 0].set_xlabel("frequency (Hz)")
    for a in ax[:, 0]:
        a.grid(True, which="both", alpha=0.3)
    return save_figure(fig, path)
