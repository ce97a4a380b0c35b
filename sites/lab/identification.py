"""Identification where the actuator is: excite the site's own setup, fit the model.

The seed's workflow is identify -> design -> test, done where the actuator is (Phillips & Spencer,
*Model-based servo-hydraulic control for real-time hybrid simulation*, NSEL report 028, 2011,
§6.2): the excitation runs through the experimental setup the test will use (emulated in process,
or the nodes behind the CAN wire), through the same hybrid loop as a test
(:func:`run_excitation`: ``run_hybrid`` with the command as a prescribed trajectory), and a fit
turns the record into the model the controllers are designed from:

- :func:`identify`: one actuator (:func:`rths.identification.siso.identify_from_record`);
- :func:`identify_mimo`: several actuators on one specimen, one test each
  (:func:`rths.identification.mimo.identify_mimo_from_records`);
- :func:`identify_table`: a shake table from its displacement and accelerometer
  (:func:`rths.controllers.shake_table.identify_table_from_record`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rths.controllers.basic import NoCompensation
from rths.controllers.shake_table import TableIdentification, identify_table_from_record
from rths.emulator.shake_table import ShakeTableSetup
from rths.identification.mimo import MimoIdentificationResult, fit_band, identify_mimo_from_records, sequential_excitation
from rths.identification.siso import (
    IdentificationResult,
    IdentifiedModel,
    band_limited_white_noise,
    excitation,
    identify_from_record,
)
from rths.sites.lab.can_setup import CanSetup
from rths.sites.loop.hybrid import TargetLimits, run_hybrid
from rths.sites.loop.local import LocalSite
from rths.structures.substructure import PrescribedTrajectory

__all__ = ["run_excitation", "identify", "identify_mimo", "identify_table", "accelerometer_of",
           "identify_benchmark_plant", "BENCHMARK_IDENTIFICATION"]

#: the excitation and fit that identify the benchmark plant: band-limited white noise of 0.4 mm
#: RMS over 0.1-100 Hz for 40 s, a 5-pole, no-zero model over 0.25-80 Hz (the structure of the
#: benchmark plant, Silva et al. 2020)
BENCHMARK_IDENTIFICATION = {"signal_kind": "blwn", "amplitude": 0.4e-3, "band_hz": (0.1, 100.0),
                                "duration_s": 40.0, "orders": (0, 5), "fit_band_hz": (0.25, 80.0)}


def run_excitation(setup, u, dt: float, *, progress: bool | Callable[[int, int], None] = False, aux=None,
                   on_step: Callable[[int], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Drive an experimental setup with the command sequence ``u``; return measured ``xm, fm``.

    ``u`` is ``(N,)`` for one actuator, ``(N, n)`` for several.  ``xm[k], fm[k]`` are the values
    at the end of the sample during which ``u[k]`` is held.  The command goes straight to the
    setup (controller ``none``) in the hybrid loop; ``aux``, if given, is the auxiliary command of
    every step (an MR damper's constant current); ``on_step(k)``, if given, is called when sample
    ``k`` has been measured (to read the setup's other sensors).  Raises ``ValueError`` if the
    setup becomes void (a limit was reached): lower the amplitude.
    ``progress``: True for a progress bar, or ``progress(k, n)`` called about once per percent
    (the experimental site reports it to the coordinator).
    """
    u = np.asarray(u, dtype=float)
    if u.ndim not in (1, 2) or u.shape[0] < 1:
        raise ValueError(f"u must be (samples,) or (samples, actuators), got shape {u.shape}")
    if u.ndim == 2 and u.shape[1] != setup.n_actuators:
        raise ValueError(f"u has {u.shape[1]} columns but the setup has {setup.n_actuators} actuators")
    # one step more, to read the measurement at the end of the last sample
    numerical = PrescribedTrajectory(np.concatenate([u, np.zeros((1,) + u.shape[1:])]), dt)
    if aux is not None:
        numerical.aux = np.asarray(aux, dtype=float).reshape(-1)
    bar = None
    n_u = u.shape[0]
    callback = (lambda k, n: progress(min(k, n_u), n_u)) if callable(progress) else None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=u.shape[0], desc="identification", unit="sample", unit_scale=True, mininterval=0.5)

        def callback(k, n):  # noqa: ARG001
            bar.update(min(k + 1, u.shape[0]) - bar.n)
    hook = None if on_step is None else (lambda k, *_: on_step(k) if k < u.shape[0] else None)
    try:
        res = run_hybrid(numerical, LocalSite(NoCompensation(dt), setup), progress=callback,
                         limits=TargetLimits(displacement=np.inf), on_step=hook)
        if callable(progress) and not res.void:
            progress(n_u, n_u)   # the loop reports each percent; the end too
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


def identify_mimo(setup, *, dt: float, amplitude: float = 0.4e-3, band_hz=(0.1, 100.0), duration_s: float = 20.0,
                  n_poles: int = 16, fit_band_hz=None, seed: int = 0, rest_s: float = 1.0, hsv_rtol: float = 5e-3,
                  iterations: int = 20, smoothing_bins: int = 11, progress: bool = False) -> MimoIdentificationResult:
    """Identify the transfer matrix of the actuators behind ``setup`` (Phillips & Spencer 2013).

    One test per actuator (:func:`rths.identification.mimo.sequential_excitation`): actuator
    ``j`` gets band-limited white noise of ``amplitude`` RMS over ``band_hz`` for ``duration_s``
    while the others hold a zero command, then ``rest_s`` of rest; each test runs through
    :func:`run_excitation` from rest, and
    :func:`rths.identification.mimo.identify_mimo_from_records` fits the model (its other
    parameters).  ``setup`` has several actuators (``n_actuators``); ``progress`` shows a bar.
    """
    n_act = int(setup.n_actuators)
    if n_act < 2:
        raise ValueError("identify_mimo needs a setup with several actuators; for one use "
                         "rths.sites.lab.identification.identify")
    fit = fit_band(band_hz, fit_band_hz)
    tests = sequential_excitation(n_act, amplitude, band_hz, duration_s, dt, seed, rest_s)
    records = [run_excitation(setup, u, dt, progress=progress) for u in tests]
    return identify_mimo_from_records(tests, records, dt=dt, amplitude=amplitude, band_hz=band_hz,
                                      duration_s=duration_s, n_poles=n_poles, fit_band_hz=fit, seed=seed,
                                      rest_s=rest_s, hsv_rtol=hsv_rtol, iterations=iterations,
                                      smoothing_bins=smoothing_bins)


def accelerometer_of(setup) -> Callable[[], float]:
    """How to read the table acceleration measured at the last step of ``setup``.

    An emulated :class:`~rths.emulator.shake_table.ShakeTableSetup` keeps it in ``am``; a CAN
    setup's master keeps the TPDO3 value of the node (``master.a``), which a node configured with
    ``shake_table = true`` sends.
    """
    if isinstance(setup, ShakeTableSetup):
        return lambda: setup.am
    if isinstance(setup, CanSetup):
        master = setup.master
        if not master.sends_acceleration:
            raise ValueError("the CAN node sends no acceleration (TPDO3): set shake_table = true "
                             "in its emulator configuration")
        return lambda: master.a[0]
    raise ValueError(f"{type(setup).__name__} measures no table acceleration")


def identify_table(setup, *, dt: float, payload_modes: int = 0, table_orders: tuple[int, int] = (0, 5),
                   amplitude: float = 0.3e-3, band_hz: tuple[float, float] = (0.2, 100.0),
                   duration_s: float = 80.0, fit_band_hz: tuple[float, float] = (0.5, 60.0),
                   payload_band_hz: tuple[float, float] = (0.5, 20.0), seed: int = 0,
                   nperseg: int | None = None, accelerometer: Callable[[], float] | None = None,
                   progress: bool = False) -> TableIdentification:
    """Identify a shake table's command-to-displacement model from its displacement and accelerometer.

    Band-limited white noise (``amplitude`` RMS over ``band_hz`` for ``duration_s``, ``seed``)
    drives the table through :func:`run_excitation`, the accelerometer read after every sample
    (``accelerometer()``, default :func:`accelerometer_of`); the fit is
    :func:`rths.controllers.shake_table.identify_table_from_record` (its other parameters).
    Keep a yielding payload elastic with the amplitude.
    """
    if not (isinstance(payload_modes, (int, np.integer)) and payload_modes >= 0):
        raise ValueError(f"payload_modes must be a non-negative integer, got {payload_modes!r}")
    read_a = accelerometer or accelerometer_of(setup)
    u = band_limited_white_noise(amplitude, band_hz, duration_s, dt, seed)
    am = np.empty(u.size)

    def read(k: int) -> None:
        am[k] = read_a()

    xm, _ = run_excitation(setup, u, dt, progress=progress, on_step=read)
    return identify_table_from_record(u, xm, am, dt=dt, payload_modes=payload_modes, table_orders=table_orders,
                                      amplitude=amplitude, band_hz=band_hz, duration_s=duration_s,
                                      fit_band_hz=fit_band_hz, payload_band_hz=payload_band_hz, seed=seed,
                                      nperseg=nperseg)
