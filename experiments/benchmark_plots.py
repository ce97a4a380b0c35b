"""Figures of a virtual RTHS benchmark run: tracking and hybrid-versus-reference response.

Plotting is kept apart from computation: these functions take :class:`rths.experiments.vrths.CaseResult`
objects already computed and write one PNG (Agg canvas, no display needed).
"""

from __future__ import annotations

from pathlib import Path

from rths.analysis.plots import _figure, save_figure


def plot_benchmark(results: dict, path, *, title: str = "") -> Path:
    """One column per case: floor-1 tracking, tracking error, floor-3 hybrid vs reference.

    Parameters
    ----------
    results : dict
        ``{case: CaseResult}`` (the nominal runs).
    path : str or Path
        PNG file to write.
    """
    cases = sorted(results)
    fig, axes = _figure(3, len(cases), size=(4.2 * len(cases), 8.0))
    for j, case in enumerate(cases):
        res = results[case]
        run = res.run
        t = run.t
        c = res.criteria
        ax = axes[0, j]
        ax.plot(t, run.xd * 1e3, lw=0.8, label="desired $x_d$")
        ax.plot(t, run.xm * 1e3, lw=0.8, ls="--", label="measured $x_m$")
        ax.set_title(f"case {case}" + (" (VOID)" if run.void else ""))
        ax.set_ylabel("floor 1 [mm]")
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[1, j]
        ax.plot(t, (run.xm - run.xd) * 1e3, lw=0.6, color="C3")
        ax.set_ylabel("$x_m - x_d$ [mm]")
        if not run.void:
            ax.text(0.02, 0.95, f"J1 {c['J1']:.2f} ms  J2 {c['J2']:.2f} %  (floor {c['J2_floor']:.2f} %)",
                    transform=ax.transAxes, va="top", fontsize=7)
        ax = axes[2, j]
        ax.plot(t, res.x_reference[:, 2] * 1e3, lw=0.8, label="reference")
        ax.plot(t, run.x_hybrid[:, 2] * 1e3, lw=0.8, ls="--", label="hybrid (RTHS)")
        ax.set_ylabel("floor 3 [mm]")
        ax.set_xlabel("time [s]")
        ax.legend(loc="upper right", fontsize=7)
        if not run.void:
            ax.text(0.02, 0.95, f"J7 {c['J7']:.1f} %  J9 {c['J9']:.1f} %", transform=ax.transAxes,
                    va="top", fontsize=7)
    if title:
        fig.suptitle(title)
    return save_figure(fig, Path(path))
