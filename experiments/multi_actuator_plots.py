"""Figures of the multi-actuator benchmark: identified vs true transfer matrix, tracking per actuator.

Drawing only; the numbers come from :mod:`rths.experiments.multi_actuator`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_transfer_matrix", "plot_tracking", "save_all"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_transfer_matrix(model, estimate=None, true_ts=None, *, f_max: float = 80.0, path=None):
    """``|G_ij|`` of the identified model (line), the smoothed estimate (dots) and the true plant (dashed)."""
    plt = _plt()
    n = model.n_inputs
    f = np.linspace(0.5, f_max, 600)
    g = model.frequency_response(f)
    g_true = None
    if true_ts is not None:
        import control

        A, B, C, D = true_ts.continuous_state_space()
        sys = control.ss(A, B, C[:n], D[:n])
        g_true = np.array([sys(2j * np.pi * x) for x in f])
    fig, axes = plt.subplots(n, n, figsize=(3.2 * n, 2.6 * n), sharex=True)
    for i in range(n):
        for j in range(n):
            ax = axes[i, j]
            if estimate is not None:
                part = estimate.band((0.5, f_max))
                ax.semilogy(part.f_hz, np.abs(part.response[:, i, j]), ".", ms=2, color="0.6", label="estimate")
            ax.semilogy(f, np.abs(g[:, i, j]), "C0", lw=1.2, label="identified model")
            if g_true is not None:
                ax.semilogy(f, np.abs(g_true[:, i, j]), "C3--", lw=0.9, label="true plant")
            ax.set_title(f"|G{i + 1}{j + 1}|  (x{i + 1} / u{j + 1})", fontsize=9)
            ax.grid(True, which="both", lw=0.3)
            if i == n - 1:
                ax.set_xlabel("Hz")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Transfer matrix: diagonal = each actuator, off-diagonal = coupling through the frame")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_tracking(runs: dict, *, window_s: tuple[float, float] | None = None, title: str = "", path=None):
    """Per actuator: desired and true displacement of each run, and the true tracking error."""
    plt = _plt()
    keys = list(runs)
    first = runs[keys[0]]
    n = first.xd.shape[1]
    fig, axes = plt.subplots(n, 2, figsize=(12, 2.4 * n), sharex=True)
    for j in range(n):
        for c, key in enumerate(keys):
            run = runs[key]
            t = run.t
            sel = slice(None) if window_s is None else (t >= window_s[0]) & (t <= window_s[1])
            x_true = run.xm - run.sensor_error if run.sensor_error is not None else run.xm
            if c == 0:
                axes[j, 0].plot(t[sel], run.xd[sel, j] * 1e3, "k", lw=1.0, label="desired")
            axes[j, 0].plot(t[sel], x_true[sel, j] * 1e3, f"C{c}", lw=0.7, label=f"{key} (true)")
            axes[j, 1].plot(t[sel], (x_true[sel, j] - run.xd[sel, j]) * 1e3, f"C{c}", lw=0.7, label=key)
        axes[j, 0].set_ylabel(f"actuator {j + 1}\nmm")
        axes[j, 1].set_ylabel("true error, mm")
        for ax in axes[j]:
            ax.grid(True, lw=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7)
    axes[-1, 0].set_xlabel("s")
    axes[-1, 1].set_xlabel("s")
    fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def save_all(prefix, records: dict, result: dict) -> list[Path]:
    """Write ``PREFIX_transfer.png``, ``PREFIX_tracking.png`` and, when run, ``PREFIX_degrading.png``."""
    from rths.experiments.multi_actuator import MultiActuatorTest

    prefix = str(prefix)
    test = MultiActuatorTest(**{k: v for k, v in result["test"].items() if k != "degradation"})
    out = []
    ident = records.get("identification")
    p = Path(prefix + "_transfer.png")
    plot_transfer_matrix(records["model"], ident.estimate if ident is not None else None,
                         test.transfer_system(), path=p)
    out.append(p)
    for key, name, title in (("tracking", "_tracking.png", "Tracking test, linear frame"),
                             ("nonlinear", "_degrading.png", "Tracking test, degrading frame")):
        if records.get(key):
            p = Path(prefix + name)
            t_peak = float(np.argmax(np.abs(records["reference"][:, 2])) * test.dt)
            plot_tracking(records[key], window_s=(max(t_peak - 1.5, 0.0), t_peak + 1.5), title=title, path=p)
            out.append(p)
    return out
