"""Identification where the actuator is: excite the site's own setup, fit the model.

The seed's workflow is identify -> design -> test, done where the actuator is (Phillips & Spencer,
*Model-based servo-hydraulic control for real-time hybrid simulation*, NSEL report 028, 2011,
§6.2): the excitation runs through the experimental setup the test will use (emulated in process,
or the nodes behind the CAN wire), through the same hybrid loop as a test, and the fit
(:func:`rths.identification.siso.identify_from_record`) turns the record into the model
file the model-based controllers are designed from.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rths.controllers.basic import NoCompensation
from rths.identification.siso import IdentificationResult, IdentifiedModel, excitation, identify_from_record
from rths.sites.loop.hybrid import TargetLimits, run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.substructure import PrescribedTrajectory

__all__ = ["run_excitation", "identify", "identify_benchmark_plant", "BENCHMARK_IDENTIFICATION"]

#: the excitation and fit that identify the benchmark plant: band-limited white noise of 0.4 mm
#: RMS over 0.1-100 Hz for 40 s, a 5-pole, no-zero model over 0.25-80 Hz (the structure of the
#: benchmark plant, Silva et al. 2020)
BENCHMARK_IDENTIFICATION = {"signal_kind": "blwn", "amplitude": 0.4e-3, "band_hz": (0.1, 100.0),
                                "duration_s": 40.0, "orders": (0, 5), "fit_band_hz": (0.25, 80.0)}


def run_excitation(setup, u, dt: float, *, progress: bool | Callable[[int, int], None] = False,
                   aux=None) -> tuple[np.ndarray, np.ndarray]:
    """Drive an experimental setup with the command sequence ``u``; return measured ``xm, fm``.

    ``xm[k], fm[k]`` are the values at the end of the sample during which ``u[k]`` is held.  The
    command goes straight to the setup (controller ``none``) in the hybrid loop; ``aux``, if
    given, is the auxiliary command of every step (an MR damper's constant current).  Raises
    ``ValueError`` if the setup becomes void (a limit was reached): lower the amplitude.
    ``progress``: True for a progress bar, or ``progress(k, n)`` called about once per percent
    (the experimental site reports it to the coordinator).
    """
    u = np.asarray(u, dtype=float)
    # one step more, to read the measurement at the end of the last sample
    numerical = PrescribedTrajectory(np.append(u, 0.0), dt)
    if aux is not None:
        numerical.aux = np.asarray(aux, dtype=float).reshape(-1)
    bar = None
    callback = (lambda k, n: progress(min(k, u.size), u.size)) if callable(progress) else None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=u.size, desc="identification", unit="sample", unit_scale=True, mininterval=0.5)

        def callback(k, n):  # noqa: ARG001
            bar.update(min(k + 1, u.size) - bar.n)
    try:
        res = run_hybrid(numerical, LocalSite(NoCompensation(dt), setup), progress=callback,
                         limits=TargetLimits(displacement=np.inf))
        if callable(progress) and not res.void:
            progress(u.size, u.size)   # the loop reports each percent; the end too
    finally:
        if bar is not None:
            bar.close()
    if res.void:
        raise ValueError(f"the identification run became void ({res.void_reason}); "
                         "lower the amplitude or the upper band edge")
    return res.xm[1:], res.fm[1:]


def identify(setup, *, dt: float, signal_kind: str = "blwn", amplitude: float = 0.4e-3,
             band_hz: tuple[float, float] = (0.1, 100.0), duration_s: float = 40.0,
             orders: tuple[int, int] = (0, 5), fit_band_hz: tuple[float, float] | None = None,
             delay: bool = False, seed: int = 0, nperseg: int | None = None,
             progress: bool | Callable[[int, int], None] = False, aux=None) -> IdentificationResult:
    """Identify the transfer system behind ``setup`` (Phillips & Spencer 2011, §6.2).

    Parameters
    ----------
    setup : rths.seams.ExperimentalSetup
        An emulated setup or a CAN setup (its nodes are then identified through the wire).
    dt : float
        Sample period of the setup.
    signal_kind, amplitude, band_hz, duration_s, seed
        The excitation (:func:`rths.identification.siso.excitation`).
    orders, fit_band_hz, delay, nperseg
        The fit (:func:`rths.identification.siso.identify_from_record`).
    progress : bool or callable
        Show a progress bar while the setup runs, or call ``progress(k, n)`` about once per percent.
    aux : sequence of float, optional
        The auxiliary command held through the test (an MR damper's current, A).
    """
    u = excitation(signal_kind, amplitude, band_hz, duration_s, dt, seed)
    xm, fm = run_excitation(setup, u, dt, progress=progress, aux=aux)
    return identify_from_record(u, xm, fm, dt=dt, signal_kind=signal_kind, amplitude=amplitude,
                                band_hz=band_hz, duration_s=duration_s, orders=orders,
                                fit_band_hz=fit_band_hz, delay=delay, seed=seed, nperseg=nperseg)


def identify_benchmark_plant(dt: float = 1.0 / 4096, seed: int = 12345, *, params=None, setup=None,
                             progress: bool = False) -> IdentifiedModel:
    """Identify the benchmark transfer system with :data:`BENCHMARK_IDENTIFICATION`.

    ``setup`` is the setup to identify (e.g. a CAN setup: the device behind the wire); by default
    the emulated benchmark plant (``params``, nominal by default) with its sensor noise.  Used by
    ``rths benchmark vrths`` when a model-based controller gets no ``--model`` file.
    """
    if setup is None:
        from rths.emulator.setup import benchmark_setup

        kw = {} if params is None else {"params": params}
        setup = benchmark_setup(dt=dt, seed=seed, noise=True, quantize=True, **kw)
    return identify(setup, dt=dt, seed=seed, progress=progress, **BENCHMARK_IDENTIFICATION).model
