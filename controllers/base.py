"""The outer-loop actuator controller interface and the registry of named controllers.

A controller sits between the numerical substructure and the transfer system. Once per sample it
takes the desired displacement of each actuator (the *trial* of OpenFresco's vocabulary) and the
latest measurements (*daq*: displacement and force, read at the previous sample) and returns the
command sent to the servo-controller (*ctrl*).

Controllers are pure numerics: no sockets, no clocks. The same object runs in the in-process
lockstep loop, behind the CAN master in the experimental site, and in replay.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from rths.errors import UserError

#: name -> ``factory(dt, **options)`` -> Controller; filled by :func:`register`.
CONTROLLERS: dict[str, type[Controller]] = {}


class Controller(ABC):
    """Outer-loop controller with the rths step interface.

    Parameters
    ----------
    dt : float
        Sample period in seconds (1/4096 for the benchmark).

    Notes
    -----
    ``step(xd, xm, fm, vd=None, ad=None)`` is called once per sample with floats (one actuator) or
    1-D arrays (several actuators).  ``vd`` and ``ad`` are the desired velocity and acceleration
    the integrator supplies; they are passed only to controllers whose class attribute
    ``uses_trial_derivatives`` is True.  Keep ``step`` cheap: the benchmark loop runs at 4096 Hz
    and the whole in-process step budget is about 10 microseconds.
    """

    #: command-line name, e.g. ``"pi-lead"``
    name: ClassVar[str] = ""
    #: one line for ``rths controllers``
    description: ClassVar[str] = ""
    #: True when the controller wants the integrator's trial velocity and acceleration
    uses_trial_derivatives: ClassVar[bool] = False
    #: True when the controller must be designed from an identified transfer-system model
    needs_model: ClassVar[bool] = False
    #: True when the controller can step a batch of runs at once (set by rths.controllers.batch)
    batchable: ClassVar[bool] = False

    def __init__(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
        self.dt = float(dt)

    @abstractmethod
    def reset(self) -> None:
        """Return to the initial state (zero history)."""

    @abstractmethod
    def step(self, xd, xm, fm, vd=None, ad=None):
        """Return the actuator command for this sample."""

    def internals(self) -> dict:
        """What the controller holds after the last step that a lab wants recorded.

        Returns
        -------
        dict
            Names to numbers or short arrays (feedforward and feedback parts, adapted
            parameters, estimated delay); empty for a controller with nothing to show.  The
            experimental site records it on the ``controller`` channel every step, so keep it
            cheap: attributes the step already computed, no new arithmetic.
        """
        return {}


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator: add a controller to :data:`CONTROLLERS` under its ``name``."""
    if not cls.name:
        raise TypeError(f"{cls.__name__} has no 'name'")
    if cls.name in CONTROLLERS and CONTROLLERS[cls.name] is not cls:
        raise TypeError(f"controller name {cls.name!r} is taken by {CONTROLLERS[cls.name].__name__}")
    CONTROLLERS[cls.name] = cls
    return cls


def available() -> dict[str, str]:
    """Names and one-line descriptions of every registered controller (imports them all)."""
    from rths import controllers as _pkg  # noqa: F401  (importing the package registers all)

    return {name: cls.description for name, cls in sorted(CONTROLLERS.items())}


def make_controller(name: str, dt: float, **options) -> Controller:
    """Build the controller called ``name``; a clear error lists the valid names."""
    available()
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise UserError(
            f"unknown controller {name!r}; choose one of: {', '.join(sorted(CONTROLLERS))}"
        ) from None
    return cls(dt, **options)



def design_controller(name: str, dt: float, *, model=None, options: dict | None = None,
                      identify: Callable | None = None) -> Controller:
    """Build a controller; model-based ones get an identified model (never the true plant).

    Parameters
    ----------
    name : str
        A registered controller (:func:`available`).
    dt : float
        Sample period (s).
    model : IdentifiedModel or str, optional
        An identified model (:class:`rths.identification.siso.IdentifiedModel`) or the path of a
        model file; used when the controller needs one (``needs_model``).
    options : dict, optional
        The controller's keyword options.
    identify : callable, optional
        ``identify(dt) -> model``, called when the controller needs a model and none is given.

    Raises
    ------
    UserError
        An unknown name, options the design refuses, or a model-based controller without a model
        and without ``identify`` (the name and options are what a user wrote).
    """
    options = dict(options or {})
    if name not in available():
        raise UserError(f"unknown controller {name!r}; choose one of: {', '.join(sorted(CONTROLLERS))}")
    cls = CONTROLLERS[name]
    if cls.needs_model:
        if model is None:
            if identify is None:
                raise UserError(f"controller {name!r} is designed from an identified model: give a model "
                                 "(a model file from `rths identify`) or an identification to run")
            model = identify(dt)
        elif isinstance(model, str):
            from rths.identification.siso import IdentifiedModel

            model = IdentifiedModel.load(model)
        options["model"] = model
    try:
        return cls(dt, **options)
    except ValueError as exc:   # an option of the right name with a value the design cannot take
        shown = {k: v for k, v in options.items() if k != "model"}
        raise UserError(f"controller {name!r} options {shown}: {exc} (check --option KEY=VALUE; "
                         f"`rths controllers {name}` lists them)") from None
    except TypeError as exc:
        valid = [n for n in inspect.signature(cls.__init__).parameters if n not in ("self", "dt", "model")]
        raise UserError(f"controller {name!r} does not take these options ({exc}); "
                         f"its options are: {', '.join(valid) or 'none'}") from None

class DiscreteSISO:
    """A scalar discrete transfer function b(z)/a(z) in direct form II transposed.

    A tiny, allocation-free filter for the hot loop (``scipy.signal.lfilter`` costs ~20 us per
    call on one sample).  Coefficients are normalised so that ``a[0] == 1``.
    """

    __slots__ = ("b", "a", "z", "n")

    def __init__(self, b, a) -> None:
        b = np.atleast_1d(np.asarray(b, dtype=float))
        a = np.atleast_1d(np.asarray(a, dtype=float))
        n = max(len(a), len(b))
        b = np.concatenate([b, np.zeros(n - len(b))]) / a[0]
        a = np.concatenate([a, np.zeros(n - len(a))]) / a[0]
        self.b = [float(v) for v in b]
        self.a = [float(v) for v in a]
        self.n = n
        self.z = [0.0] * (n - 1)

    def reset(self) -> None:
        self.z = [0.0] * (self.n - 1)

    def step(self, u: float) -> float:
        b, a, z = self.b, self.a, self.z
        y = b[0] * u + (z[0] if z else 0.0)
        for i in range(len(z)):
            nxt = z[i + 1] if i + 1 < len(z) else 0.0
            z[i] = b[i + 1] * u - a[i + 1] * y + nxt
        return y


def tustin(num, den, dt: float) -> DiscreteSISO:
    """Discretise the continuous transfer function ``num(s)/den(s)`` with Tustin (bilinear).

    Uses :func:`scipy.signal.bilinear` and returns a :class:`DiscreteSISO` ready for the hot loop.
    """
    from scipy import signal

    b, a = signal.bilinear(np.atleast_1d(num), np.atleast_1d(den), fs=1.0 / dt)
    return DiscreteSISO(b, a)
