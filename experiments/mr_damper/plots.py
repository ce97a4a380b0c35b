"""Figures of the MR damper experiments (:mod:`rths.experiments.mr_damper`).

Response histories of the semi-actively controlled building, the damper's force-displacement and
force-velocity loops, the peak-response table as bar charts, the damper's force tracking, and the
actuator's frequency responses across damper currents (control-structure interaction).  Plotting
only: every function takes results computed elsewhere and writes one PNG (the conventions of
:mod:`rths.analysis.plots`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rths.analysis.plots import _figure, save_figure

__all__ = ["plot_building_histories", "plot_damper_loops", "plot_peak_responses", "plot_force_tracking",
           "plot_csi", "plot_weight_sweep", "plot_oil_column_study", "plot_all", "STRATEGY_LABELS"]

STRATEGY_LABELS = {
    "uncontrolled": "uncontrolled",
    "passive_off": "passive-off (0 A)",
    "passive_on": "passive-on (2.5 A)",
    "clipped_optimal": "clipped-optimal",
    "clipped_optimal_shaped": "clipped-optimal + command shaping",
}
_COLOURS = {"uncontrolled": "0.6", "passive_off": "tab:blue", "passive_on": "tab:orange",
            "clipped_optimal": "tab:green", "clipped_optimal_shaped": "tab:red"}


def _runs(histories: dict, record: str) -> dict:
    return {key[1]: res for key, res in histories.items()
            if isinstance(key, tuple) and len(key) == 2 and key[0] == record}


def plot_building_histories(histories: dict, record: str, path) -> Path:
    """First-storey drift, roof displacement and the damper current over time, one line per strategy.

    Parameters
    ----------
    histories : dict
        ``{(record, strategy): SemiActiveResult}`` as :func:`run_mr_damper_benchmark` fills it.
    record : str
        Which record.
    path : str or Path
        PNG file.
    """
    runs = _runs(histories, record)
    fig, ax = _figure(3, size=(9.0, 8.0))
    for strategy, res in runs.items():
        kw = {"color": _COLOURS.get(strategy), "lw": 0.8, "label": STRATEGY_LABELS.get(strategy, strategy)}
        ax[0, 0].plot(res.t, 1e3 * res.drift[:, 0], **kw)
        ax[1, 0].plot(res.t, 1e3 * res.x[:, -1], **kw)
        if res.current is not None and strategy.startswith("clipped"):
            ax[2, 0].plot(res.t, res.current, **kw)
    ax[0, 0].set_ylabel("storey-1 drift (mm)")
    ax[1, 0].set_ylabel("roof displacement (mm)")
    ax[2, 0].set_ylabel("coil current (A)")
    ax[2, 0].set_xlabel("time (s)")
    ax[0, 0].legend(fontsize=7, ncol=2)
    ax[0, 0].set_title(f"semi-active RTHS, {record}")
    for a in ax[:, 0]:
        a.grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_damper_loops(histories: dict, record: str, path) -> Path:
    """The damper's force against displacement and against velocity, per strategy with a damper."""
    runs = {s: r for s, r in _runs(histories, record).items() if r.f_true is not None}
    fig, ax = _figure(1, 2, size=(10.0, 4.5))
    for strategy, res in runs.items():
        kw = {"color": _COLOURS.get(strategy), "lw": 0.5, "label": STRATEGY_LABELS.get(strategy, strategy)}
        v = np.gradient(res.x_true, res.dt)
        ax[0, 0].plot(1e3 * res.x_true, res.f_true / 1e3, **kw)
        ax[0, 1].plot(v, res.f_true / 1e3, **kw)
    ax[0, 0].set_xlabel("damper displacement (mm)")
    ax[0, 1].set_xlabel("damper velocity (m/s)")
    for a in ax[0]:
        a.set_ylabel("damper force (kN)")
        a.grid(True, alpha=0.3)
    ax[0, 0].legend(fontsize=7)
    ax[0, 0].set_title(f"damper loops, {record}")
    return save_figure(fig, path)


def plot_peak_responses(result: dict, path) -> Path:
    """Peak storey drifts and absolute floor accelerations as grouped bars, one row per record."""
    records = result["records"]
    fig, ax = _figure(len(records), 2, size=(10.0, 3.4 * len(records)))
    for r, (name, entry) in enumerate(records.items()):
        strategies = list(entry)
        width = 0.8 / len(strategies)
        for col, (key, scale, label) in enumerate((("peak_drift_m", 1e3, "peak drift (mm)"),
                                                   ("peak_accel_mps2", 1.0, "peak abs. acceleration (m/s^2)"))):
            a = ax[r, col]
            for j, strategy in enumerate(strategies):
                vals = scale * np.asarray(entry[strategy][key])
                a.bar(np.arange(vals.size) + (j - (len(strategies) - 1) / 2) * width, vals, width,
                      color=_COLOURS.get(strategy), label=STRATEGY_LABELS.get(strategy, strategy))
            a.set_xticks(np.arange(3), ["storey 1", "storey 2", "storey 3"] if col == 0 else
                         ["floor 1", "floor 2", "floor 3"])
            a.set_ylabel(label)
            a.set_title(name)
            a.grid(True, axis="y", alpha=0.3)
        if r == 0:
            ax[0, 0].legend(fontsize=7)
    return save_figure(fig, path)


def plot_force_tracking(tracking: dict, path) -> Path:
    """Desired and measured damper force, and the current, for each force law.

    ``tracking`` is ``{law: result of run_force_tracking}``.
    """
    fig, ax = _figure(len(tracking) + 1, size=(9.0, 2.4 * (len(tracking) + 1)))
    for r, (law, res) in enumerate(tracking.items()):
        a = ax[r, 0]
        a.plot(res["t"], res["f_desired"] / 1e3, "k-", lw=1.0, label="desired")
        a.plot(res["t"], res["f_measured"] / 1e3, "-", lw=0.7, color="tab:red", label="measured")
        a.set_ylabel("force (kN)")
        a.set_title(f"{law}: NRMS {res['metrics']['force_nrms_percent']:.1f} %", fontsize=9)
        a.grid(True, alpha=0.3)
        ax[-1, 0].plot(res["t"], res["current"], lw=0.7, label=law)
    ax[0, 0].legend(fontsize=7)
    first = next(iter(tracking.values()))
    ax[-1, 0].plot(first["t"], first["current_desired"], "k--", lw=0.8, label="current behind the desired force")
    ax[-1, 0].set_ylabel("coil current (A)")
    ax[-1, 0].set_xlabel("time (s)")
    ax[-1, 0].legend(fontsize=7)
    ax[-1, 0].grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_csi(csi: dict, path) -> Path:
    """``x_m / x_cmd`` magnitude and phase at each damper current, and the tracking across currents.

    ``csi`` is the result of :func:`~rths.experiments.mr_damper.run_csi` (with its
    ``frf_curves``).
    """
    from rths.emulator.damper_transfer_system import LARGE_SCALE_ACTUATOR_TF

    fig, ax = _figure(3, size=(8.0, 9.0))
    for cur, curve in csi["frf_curves"].items():
        f = np.asarray(curve["f_hz"])
        ax[0, 0].semilogx(f, curve["magnitude_db"], lw=1.0, label=f"{cur} A")
        ax[1, 0].semilogx(f, curve["phase_deg"], lw=1.0, label=f"{cur} A")
    num, den = LARGE_SCALE_ACTUATOR_TF
    f = np.logspace(-1, np.log10(30.0), 200)
    s = 2j * np.pi * f
    g = np.polyval(num, s) / np.polyval(den, s)
    g = g / abs(np.polyval(num, 0) / np.polyval(den, 0))
    ax[0, 0].semilogx(f, 20 * np.log10(np.abs(g)), "k--", lw=0.8, label="rigid specimen (model)")
    ax[1, 0].semilogx(f, np.degrees(np.unwrap(np.angle(g))), "k--", lw=0.8)
    ax[0, 0].set_ylabel("|x_m / x_cmd| (dB)")
    ax[1, 0].set_ylabel("phase (deg)")
    ax[1, 0].set_xlabel("frequency (Hz)")
    ax[0, 0].legend(fontsize=7)
    ax[0, 0].set_title("actuator response across damper currents (CSI)")
    currents = list(csi["currents"])
    names = list(next(iter(csi["currents"].values()))["tracking"])
    width = 0.8 / len(names)
    for j, name in enumerate(names):
        delays = [csi["currents"][c]["tracking"][name]["delay_ms"] for c in currents]
        ax[2, 0].bar(np.arange(len(currents)) + (j - (len(names) - 1) / 2) * width, delays, width, label=name)
    ax[2, 0].set_xticks(np.arange(len(currents)), [f"{c} A" for c in currents])
    ax[2, 0].set_ylabel("tracking delay (ms)")
    ax[2, 0].set_title(f"tracking delay (model-based design at {csi['design_current_A']:g} A)", fontsize=9)
    ax[2, 0].legend(fontsize=7)
    for a in ax[:, 0]:
        a.grid(True, alpha=0.3)
    return save_figure(fig, path)


def plot_weight_sweep(sweep: dict, path) -> Path:
    """Clipped-optimal with and without command shaping over the LQR drift weight: the normalised
    peak drift (max over storeys of peak / uncontrolled) per record, and the law's switching rate.

    Parameters
    ----------
    sweep : dict
        :func:`rths.experiments.mr_damper.weight_sweep`'s result.
    """
    fig, ax = _figure(2, size=(8.0, 7.0))
    styles = ("-", "--", ":", "-.")
    for (name, entry), ls in zip(sweep["records"].items(), styles):
        for law, rows in entry.items():
            q = [r["q_drift"] for r in rows]
            kw = {"color": _COLOURS[law], "ls": ls, "marker": "o", "ms": 3, "label": f"{name}: {STRATEGY_LABELS[law]}"}
            ax[0, 0].plot(q, [r["normalised_peak_drift"] for r in rows], **kw)
            ax[1, 0].plot(q, [r["law_switches_per_s"] for r in rows], **kw)
    for law, best in sweep["best"].items():
        ax[0, 0].axvline(best["q_drift"], color=_COLOURS[law], lw=0.6, alpha=0.6)
    ax[0, 0].set_ylabel("normalised peak drift")
    ax[1, 0].set_ylabel("law switches per second")
    ax[1, 0].set_xlabel("LQR drift weight q_drift")
    for a in ax[:, 0]:
        a.set_xscale("log")
        a.grid(True, alpha=0.3)
    ax[0, 0].legend(fontsize=7)
    return save_figure(fig, path)


def plot_oil_column_study(study: dict, ideal: dict, path) -> Path:
    """Clipped-optimal with and without command shaping against the actuator's oil column: the
    normalised peak drift and the actuator's true tracking error J2_true per record, with the
    lab's actuator, with the stiffened columns, and (dashed) with an ideal actuator.

    Parameters
    ----------
    study : dict
        :func:`rths.experiments.mr_damper.oil_column_study`'s result.
    ideal : dict
        ``{record: {law: normalised peak drift}}`` with an ideal actuator (may be empty).
    """
    fig, ax = _figure(2, size=(8.0, 6.5))
    names = list(study["records"])
    keys = [f"{f:g}" for f in study["factors"]]
    laws = ("clipped_optimal", "clipped_optimal_shaped")
    width = 0.8 / (len(keys) * len(laws))
    for i, name in enumerate(names):
        for j, key in enumerate(keys):
            for k, law in enumerate(laws):
                m = study["records"][name][key][law]
                xpos = i + (j * len(laws) + k - (len(keys) * len(laws) - 1) / 2) * width
                kw = {"width": width, "color": _COLOURS[law], "alpha": 1.0 if j == 0 else 0.5,
                          "label": f"{STRATEGY_LABELS[law]}, oil column x{key}" if i == 0 else None}
                ax[0, 0].bar(xpos, m["normalised_peak_drift"], **kw)
                ax[1, 0].bar(xpos, m["J2_true"] or np.nan, **kw)
        for law in laws:
            if law in ideal.get(name, {}):
                ax[0, 0].hlines(ideal[name][law], i - 0.42, i + 0.42, colors=_COLOURS[law], linestyles="--", lw=1,
                                label=f"{STRATEGY_LABELS[law]}, ideal actuator" if i == 0 else None)
    lo = min(study["records"][n][key][law]["normalised_peak_drift"] for n in names for key in keys for law in laws)
    ax[0, 0].set_ylim(0.95 * lo, None)
    ax[0, 0].set_ylabel("normalised peak drift")
    ax[1, 0].set_ylabel("J2_true (%)")
    for a in ax[:, 0]:
        a.set_xticks(range(len(names)), names)
        a.grid(True, axis="y", alpha=0.3)
    ax[0, 0].legend(fontsize=7)
    return save_figure(fig, path)


def plot_all(result: dict, histories: dict, prefix) -> list[Path]:
    """Every figure of a benchmark run: ``PREFIX_peaks.png``, ``PREFIX_<record>_histories.png``,
    ``PREFIX_<record>_loops.png``, ``PREFIX_force_tracking.png``, ``PREFIX_csi.png``."""
    prefix = str(prefix)
    paths = [plot_peak_responses(result, f"{prefix}_peaks.png")]
    for name in result["records"]:
        paths.append(plot_building_histories(histories, name, f"{prefix}_{name}_histories.png"))
        paths.append(plot_damper_loops(histories, name, f"{prefix}_{name}_loops.png"))
    tracking = {key[1]: res for key, res in histories.items()
                if isinstance(key, tuple) and key[0] == "force_tracking"}
    if tracking:
        paths.append(plot_force_tracking(tracking, f"{prefix}_force_tracking.png"))
    if "csi" in histories:
        paths.append(plot_csi(histories["csi"], f"{prefix}_csi.png"))
    if "weight_sweep" in result:
        paths.append(plot_weight_sweep(result["weight_sweep"], f"{prefix}_weight_sweep.png"))
    if "oil_column_study" in result:
        from rths.experiments.mr_damper.studies import ideal_normalised_peak_drift

        ideal = {name: {law: v for law in entry if (v := ideal_normalised_peak_drift(entry, law)) is not None}
                 for name, entry in result["records"].items()}
        paths.append(plot_oil_column_study(result["oil_column_study"], ideal, f"{prefix}_oil_column.png"))
    return paths
