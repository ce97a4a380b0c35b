"""Evaluation criteria J1-J9 of the virtual RTHS benchmark.

Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark control problem for real-time hybrid
simulation", Mech. Syst. Signal Process. 135 (2020).  rths follows the numbering of the benchmark's
released MATLAB code ("RTHS code RT V23"), not the paper's equations:

======  =====================================================================
J1      tracking delay (ms): the lag k in 0..49 samples maximising the Pearson
        correlation of x_d(i) and x_m(i + k)
J2      NRMS tracking error (%): std(x_m - x_d) / std(x_d)
J3      peak tracking error (%): max|x_m - x_d| / max|x_d|
J4      NRMS error (%) of the hybrid response against the reference, floor 1
J5      peak error (%) against the reference, floor 1
J6, J7  NRMS error (%) against the reference, floors 2 and 3
J8, J9  peak error (%) against the reference, floors 2 and 3
======  =====================================================================

(The paper's equations call the floor-2/3 NRMS errors J5/J6 and the floor-1 peak error J7.)
"Hybrid response" is the displacement of the numerical substructure as the integrator computed
it; the reference is the exact linear response of the whole structure to the same ground motion.
NRMS errors remove the mean (standard deviations), peak errors do not.

Beyond the benchmark's criteria, three figures say what the sensors cannot:

==========  ==================================================================================
J2_floor    J2 of an ideal actuator whose measurement carries the run's sensor noise and
            quantisation, ``std(e) / std(x_d)`` with ``e = x_m - x_true``: the measured J2 of a
            perfect controller.  It is not a lower bound to subtract: the errors add in
            quadrature, not linearly (``J2^2 ~ J2_true^2 + J2_floor^2`` when the tracking error
            and the noise are uncorrelated).
J2_true     NRMS tracking error (%) of the *true* (noise-free) actuator displacement,
            ``std(x_true - x_d) / std(x_d)``: what the actuator did, not what its sensor read.
            Only an emulator (or a lab with an independent reference sensor) knows ``x_true``.
J1_signed   tracking delay (ms) with a sign and a fraction of a sample: the lag ``k`` in
            ``-J1_MAX_LAG..+J1_MAX_LAG`` samples maximising the Pearson correlation of
            ``x_d(i)`` and ``x_m(i + k)``, refined by the vertex of the parabola through the
            correlation at ``k - 1, k, k + 1``.  Positive when the measurement lags the
            desired displacement, negative when it leads.  The benchmark's J1 searches
            non-negative whole lags only, so a lead reads 0 there.
==========  ==================================================================================

The three-point parabolic refinement of a correlation peak is the classic sub-sample time-delay
estimator (Jacovitti & Scarano, "Discrete time techniques for time delay estimation", IEEE Trans.
Signal Process. 41(2), 1993); its bias is far below one sample for signals whose bandwidth is
small against the sample rate (earthquake responses at 4096 Hz).
"""

from __future__ import annotations

import numpy as np

#: the benchmark's J1 search window, in samples
J1_MAX_LAG = 50
#: the criteria reported for every run of a hybrid loop (None where a run cannot give one)
CRITERIA = ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9", "J2_floor", "J2_true", "J1_signed")


def tracking_delay(xd: np.ndarray, xm: np.ndarray, dt: float, max_lag: int = J1_MAX_LAG) -> float:
    """J1: the lag (s) in ``0..max_lag-1`` samples that maximises corr(x_d(i), x_m(i + k))."""
    xd = np.asarray(xd, dtype=float)
    xm = np.asarray(xm, dtype=float)
    n = len(xd)
    best_k, best_r = 0, -np.inf
    for k in range(min(max_lag, n - 2)):
        a, b = xd[: n - k], xm[k:]
        r = np.corrcoef(a, b)[0, 1]
        if r > best_r:
            best_k, best_r = k, r
    return best_k * dt


def _lag_correlations(xd: np.ndarray, xm: np.ndarray, lags) -> np.ndarray:
    """Pearson correlation of ``x_d(i)`` and ``x_m(i + k)`` over the overlap, for each lag ``k``."""
    n = len(xd)
    out = np.empty(len(lags))
    for j, k in enumerate(lags):
        a, b = (xd[: n - k], xm[k:]) if k >= 0 else (xd[-k:], xm[: n + k])
        out[j] = np.corrcoef(a, b)[0, 1]
    return out


def signed_tracking_delay(xd: np.ndarray, xm: np.ndarray, dt: float, max_lag: int = J1_MAX_LAG) -> float:
    """J1_signed: the sub-sample lag (s) of ``x_m`` behind ``x_d``, negative for a lead.

    The lag ``k`` in ``-max_lag..max_lag`` samples that maximises corr(x_d(i), x_m(i + k)),
    refined to a fraction of a sample by the vertex of the parabola through the correlations at
    ``k - 1, k, k + 1`` (Jacovitti & Scarano 1993).  A maximum at the edge of the window is not
    refined (the true lag may lie beyond it).

    Parameters
    ----------
    xd, xm : (N,) arrays
        Desired and measured displacement.
    dt : float
        Sample period (s).
    max_lag : int
        Half-width of the search window in samples (default 50, the benchmark's J1 window).

    Returns
    -------
    float
        The delay in seconds (NaN when either signal is constant).
    """
    xd = np.asarray(xd, dtype=float)
    xm = np.asarray(xm, dtype=float)
    if xd.shape != xm.shape or xd.ndim != 1:
        raise ValueError(f"xd and xm must be 1-D arrays of the same length; got {xd.shape} and {xm.shape}")
    m = min(int(max_lag), len(xd) - 3)
    if m < 1:
        raise ValueError(f"need more than 4 samples to estimate a delay, got {len(xd)}")
    lags = np.arange(-m, m + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = _lag_correlations(xd, xm, lags)
    if not np.any(np.isfinite(r)):
        return float("nan")
    return float(peak_lag(r, lags) * dt)


def peak_lag(rho: np.ndarray, lags: np.ndarray) -> float:
    """The lag of the correlation peak, refined to a fraction of a sample by the parabola through
    the peak and its two neighbours (kept at the sample when the three are not concave)."""
    i = int(np.nanargmax(rho))
    frac = 0.0
    if 0 < i < len(rho) - 1:
        r0, r1, r2 = rho[i - 1], rho[i], rho[i + 1]
        curv = r0 - 2.0 * r1 + r2
        if curv < 0:
            frac = 0.5 * (r0 - r2) / curv
    return float(lags[i] + frac)


def nrms(error: np.ndarray, signal: np.ndarray) -> float:
    """Normalised RMS error in percent: ``std(error) / std(signal) * 100``."""
    return float(np.std(error) / np.std(signal) * 100.0)


def peak_error(error: np.ndarray, signal: np.ndarray) -> float:
    """Peak error in percent: ``max|error| / max|signal| * 100``."""
    return float(np.max(np.abs(error)) / np.max(np.abs(signal)) * 100.0)


def evaluate(
    dt: float,
    xd: np.ndarray,
    xm: np.ndarray,
    x_hybrid: np.ndarray,
    x_reference: np.ndarray,
    sensor_error: np.ndarray | None = None,
    true_x: np.ndarray | None = None,
) -> dict[str, float]:
    """Compute J1-J9, ``J1_signed`` (and ``J2_floor``, ``J2_true`` when the truth is given).

    Parameters
    ----------
    dt : float
        Sample period (s).
    xd, xm : (N,) arrays
        Desired and measured actuator displacement.
    x_hybrid, x_reference : (N, 3) arrays
        Floor displacements of the hybrid simulation and of the reference.
    sensor_error : (N,) array, optional
        Measured minus true actuator displacement (noise plus quantisation) for ``J2_floor``.
    true_x : (N,) array, optional
        True (noise-free) actuator displacement for ``J2_true``.

    Returns
    -------
    dict
        ``J1`` and ``J1_signed`` in ms, ``J2``-``J9`` (and ``J2_floor``, ``J2_true``) in
        percent.  ``J2_floor`` and ``J2_true`` are None when their input is not given.
    """
    xd = np.asarray(xd, dtype=float)
    xm = np.asarray(xm, dtype=float)
    xh = np.asarray(x_hybrid, dtype=float)
    xr = np.asarray(x_reference, dtype=float)
    if xh.shape != xr.shape or xh.ndim != 2 or xh.shape[1] < 3:
        raise ValueError(f"x_hybrid and x_reference must both be (N, 3); got {xh.shape} and {xr.shape}")
    e = xm - xd
    dh = xh - xr
    out = {
        "J1": tracking_delay(xd, xm, dt) * 1e3,
        "J1_signed": signed_tracking_delay(xd, xm, dt) * 1e3,
        "J2": nrms(e, xd),
        "J3": peak_error(e, xd),
        "J4": nrms(dh[:, 0], xr[:, 0]),
        "J5": peak_error(dh[:, 0], xr[:, 0]),
        "J6": nrms(dh[:, 1], xr[:, 1]),
        "J7": nrms(dh[:, 2], xr[:, 2]),
        "J8": peak_error(dh[:, 1], xr[:, 1]),
        "J9": peak_error(dh[:, 2], xr[:, 2]),
    }
    out["J2_floor"] = None if sensor_error is None else nrms(_same_length(sensor_error, xd, "sensor_error"), xd)
    out["J2_true"] = None if true_x is None else nrms(_same_length(true_x, xd, "true_x") - xd, xd)
    return out


def _same_length(values, xd: np.ndarray, field: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.shape != xd.shape:
        raise ValueError(f"{field} must have the shape of xd {xd.shape}; got {v.shape}")
    return v


#: the tracking criteria of one interface (one actuator); the others describe the whole structure
INTERFACE_KEYS = ("J1", "J1_signed", "J2", "J3", "J2_true", "J2_floor", "peak_force_N")


def combine_interfaces(per_interface: dict[str, dict]) -> dict:
    """The criteria of a test with several interfaces (several labs) from each interface's.

    Each interface's dict is what a one-interface test reports (J1-J9 and the rest, computed
    with that interface's actuator).  The whole test keeps the same keys: J4-J9 describe the
    structure's response, the same from every interface; the tracking criteria (J1, J2, J3,
    J2_true, J2_floor, the peak force) are the worst interface's, J1_signed the one of largest
    magnitude, so a test is as good as its worst-tracked interface.  A criterion unknown at
    any interface (None: no truth behind a CAN wire) is unknown for the whole test.  ``void``
    is any interface's.  The per-interface figures are under ``"interfaces"``:
    ``{name: {J1, J1_signed, J2, J3, J2_true, J2_floor, peak_force_N}}``.
    """
    if not per_interface:
        raise ValueError("combine_interfaces needs the criteria of at least one interface")
    names = list(per_interface)
    first = per_interface[names[0]]
    out = {k: v for k, v in first.items() if k not in INTERFACE_KEYS}
    for key in INTERFACE_KEYS:
        values = [per_interface[n].get(key) for n in names]
        if any(v is None for v in values) or not values:
            out[key] = None
        elif key == "J1_signed":
            out[key] = max(values, key=abs)
        else:
            out[key] = max(values)
    out["void"] = any(bool(per_interface[n].get("void")) for n in names)
    out["interfaces"] = {n: {k: per_interface[n].get(k) for k in INTERFACE_KEYS} for n in names}
    return out


def with_floors(criteria: dict, floors: dict[str, float | None]) -> dict:
    """``criteria`` of a multi-interface test with each interface's ``J2_floor`` filled in where it
    was unknown (a lab behind a CAN wire computes its own floor from its measurement chain), and
    the whole test's ``J2_floor`` the worst interface's once every one is known."""
    interfaces = criteria.get("interfaces") or {}
    for name, floor in floors.items():
        if name in interfaces and interfaces[name].get("J2_floor") is None and floor is not None:
            interfaces[name]["J2_floor"] = floor
    values = [i.get("J2_floor") for i in interfaces.values()]
    if values and all(v is not None for v in values):
        criteria["J2_floor"] = max(values)
    return criteria
