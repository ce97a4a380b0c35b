"""A uniaxial shake table: servo-hydraulic actuator, table platform and payload, with CSI.

The table follows the seed's chapter 8 (Phillips & Spencer, *Model-based servo-hydraulic control
for real-time hybrid simulation*, NSEL report 028, 2011; Phillips, Wierschem & Spencer,
"Model-based multi-metric control of uniaxial shake tables", Earthquake Eng. Struct. Dyn. 43(5),
2014): one actuator drives a platform on which the specimen (the *payload*) stands; the payload's
base shear acts back on the platform, so the specimen's dynamics are part of the table's
(control-structure interaction, Dyke, Spencer, Quast & Sain, J. Eng. Mech. 121(2), 1995).

The actuator is the servo-valve and chamber of the virtual RTHS benchmark (Silva, Gomez,
Maghareh, Dyke & Spencer, MSSP 135, 2020) with the force (delta-P) stabilisation that shake-table
servo-controllers add to their displacement loop, because a mass load alone leaves the oil-column
mode undamped (with the benchmark actuator and a 200 kg platform it is unstable)::

    Q'' + b1 Q' + b2 Q = a1b0 (g u - x_t - k_p f)      servo-controller + servo-valve
    f' = Q - a3 f - a2 x_t'                            chamber with natural velocity feedback
    m_t x_t'' + c_t x_t' + k_t x_t = f + V_b           platform (bearings c_t, centring k_t)
    M_p y'' + C_p y' + K_p y (+ r_h) = -M_p 1 x_t''    payload, y = floor drifts from the table

``V_b`` is the payload's base shear.  Absolute floor coordinates ``x_i = x_t + y_i`` make the
whole system one symmetric mass-damping-stiffness system driven by ``f`` at the table DOF.

Payloads:

* :meth:`LinearPayload.bare`: no specimen;
* :func:`two_storey_building`: a two-storey linear shear building (modal damping);
* :class:`YieldingPayload`: a one-storey structure whose storey is a Bouc-Wen hysteretic spring
  (:class:`rths.structures.hysteresis.BoucWenStorey`): it yields under the scaled records.

Transfer systems (:class:`rths.emulator.transfer_system.TransferSystem`, so they drop into
:class:`rths.emulator.setup.EmulatedSetup`, and behind a CAN node once the emulator host builds
them): :class:`LinearShakeTable`
(exact zero-order-hold discretisation) and :class:`YieldingShakeTable` (the linear part exact,
the hysteretic storey force with a first-order hold, predictor-corrector per sample).  Their
``acceleration`` is the table platform's absolute acceleration, what the table accelerometer
measures.

The accelerometer's noise and A/D live in the setup layer, as the displacement and force
sensors' do: :class:`ShakeTableSetup` adds an acceleration channel to
:class:`~rths.emulator.setup.EmulatedSetup`; :func:`shake_table_setup` builds the whole chain.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.linalg import expm, matrix_balance

from rths.structures.hysteresis import BoucWenStorey
from rths.structures.models import modal_damping, shear_building_stiffness

from .limits import Limits
from .plant_params import BENCHMARK_PARAMS, ServoHydraulicParams
from .sensors import DISPLACEMENT_M_PER_V, FORCE_N_PER_V, FULL_SCALE_V, NOISE_RMS_F, NOISE_RMS_X, BandLimitedNoise, Converter
from .setup import EmulatedSetup
from .transfer_system import TransferSystem

__all__ = [
    "TableParams", "TABLE_PARAMS", "TABLE_LIMITS", "LinearPayload", "YieldingPayload",
    "two_storey_building", "yielding_storey", "PAYLOADS", "payload", "LinearShakeTable",
    "YieldingShakeTable", "make_shake_table", "ShakeTableSetup", "shake_table_setup",
    "ACCEL_NOISE_RMS", "ACCEL_M_PER_S2_PER_V", "G",
]

#: standard gravity (m/s^2)
G = 9.80665
#: accelerometer scaling: +/-3.8 V of the 18-bit A/D is +/-4 g
ACCEL_M_PER_S2_PER_V = 4.0 * G / FULL_SCALE_V
#: accelerometer noise RMS at the loop rate (m/s^2), band-limited white: about 0.1 mg
ACCEL_NOISE_RMS = 1.0e-3


@dataclass(frozen=True)
class TableParams:
    """The table without its payload: actuator, servo-controller and platform.

    Parameters
    ----------
    actuator : ServoHydraulicParams
        Servo-valve and chamber (``a1b0, a2, a3, b1, b2, gain``; its ``me, ce, ke`` are not
        used): by default the virtual RTHS benchmark's (Silva et al. 2020).
    mass : float
        Moving mass of the platform and piston (kg).
    damping : float
        Viscous damping of the bearings (N s/m).
    stiffness : float
        Centring stiffness (N/m), 0 for a free platform.
    pressure_feedback : float
        Force (delta-P) feedback gain of the servo-controller, metres of valve error per newton
        of actuator force.  The default 5e-7 m/N damps the oil-column mode of a 200-350 kg
        moving mass on the benchmark actuator (poles at 14-30 Hz with damping ratios above 0.3).
    """

    actuator: ServoHydraulicParams = BENCHMARK_PARAMS
    mass: float = 200.0
    damping: float = 100.0
    stiffness: float = 0.0
    pressure_feedback: float = 5.0e-7

    def __post_init__(self) -> None:
        if not isinstance(self.actuator, ServoHydraulicParams):
            raise ValueError("TableParams.actuator must be a ServoHydraulicParams")
        for f in fields(self):
            if f.name == "actuator":
                continue
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"TableParams.{f.name} must be finite and >= 0, got {value!r}")
        if self.mass <= 0:
            raise ValueError(f"TableParams.mass must be a positive mass in kg, got {self.mass!r}")


#: The default table: the benchmark actuator on a 200 kg platform with delta-P stabilisation.
TABLE_PARAMS = TableParams()
#: Limits of the table: +/-25 mm stroke (the benchmark's 18-bit displacement channel reads
#: +/-30 mm), 0.3 m/s, the benchmark actuator's 8900 N.
TABLE_LIMITS = Limits(stroke=25e-3, velocity=0.3, force=8900.0)


# ---------------------------------------------------------------------------------------------
# payloads
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LinearPayload:
    """A linear specimen on the table, by its fixed-base matrices.

    ``M y'' + C y' + K y = -M 1 a_t``: floor displacements ``y`` relative to the table (floor 1
    first), ``a_t`` the table acceleration.

    Parameters
    ----------
    M, C, K : array_like, shape (n, n)
        Fixed-base mass (kg), damping (N s/m) and stiffness (N/m); ``n = 0`` for the bare table.
    name : str
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    name: str = "linear"

    def __post_init__(self) -> None:
        mats = []
        for key in ("M", "C", "K"):
            mat = np.asarray(getattr(self, key), dtype=float)
            mats.append(mat.reshape(0, 0) if mat.size == 0 else np.atleast_2d(mat))
        n = mats[0].shape[0]
        for key, mat in zip(("M", "C", "K"), mats):
            if mat.shape != (n, n) or not np.all(np.isfinite(mat)):
                raise ValueError(f"payload {key} must be a finite ({n}, {n}) matrix, got shape {mat.shape}")
            object.__setattr__(self, key, mat)
        if n and np.any(np.linalg.eigvalsh(0.5 * (mats[0] + mats[0].T)) <= 0):
            raise ValueError("payload M must be positive definite: give every floor a mass")

    @property
    def n(self) -> int:
        """Number of payload floors."""
        return self.M.shape[0]

    @classmethod
    def bare(cls) -> LinearPayload:
        """No specimen: the bare table."""
        z = np.zeros((0, 0))
        return cls(z, z, z, "bare")

    def fixed_base_frequencies_hz(self) -> np.ndarray:
        """Natural frequencies of the payload on a fixed base (Hz)."""
        if not self.n:
            return np.zeros(0)
        lam = np.linalg.eigvals(np.linalg.solve(self.M, self.K)).real
        return np.sort(np.sqrt(np.maximum(lam, 0.0))) / (2 * np.pi)


def two_storey_building(masses=(75.0, 75.0), frequency_hz: float = 3.0, zeta: float = 0.02) -> LinearPayload:
    """A two-storey shear building with equal storey stiffnesses, first mode at ``frequency_hz``.

    With equal floor masses ``m`` and storey stiffnesses ``k`` the modes are
    ``w^2 = (3 -/+ sqrt 5)/2 k/m`` (0.382 and 2.618 ``k/m``): 3.0 and 7.85 Hz by default.
    Modal damping ``zeta`` in both modes (Chopra, *Dynamics of Structures*, 4th ed., §11.4).
    """
    m = np.asarray(masses, dtype=float)
    if m.shape != (2,) or np.any(m <= 0):
        raise ValueError(f"masses must be two positive floor masses in kg, got {masses!r}")
    if not frequency_hz > 0:
        raise ValueError(f"frequency_hz must be positive, got {frequency_hz!r}")
    M = np.diag(m)
    K1 = shear_building_stiffness([1.0, 1.0])
    lam1 = np.min(np.linalg.eigvals(np.linalg.solve(M, K1)).real)
    k = (2 * np.pi * frequency_hz) ** 2 / lam1
    K = k * K1
    return LinearPayload(M, modal_damping(M, K, zeta), K, "two_storey")


@dataclass
class YieldingPayload:
    """A one-storey structure on the table whose storey is a Bouc-Wen hysteretic spring.

    Storey force ``c y' + alpha k0 y + (1 - alpha) k0 dy z`` (Bouc 1967; Wen 1976), ``y`` the
    drift from the table.

    Parameters
    ----------
    mass : float
        Floor mass (kg).
    storey : BoucWenStorey
        The hysteretic storey.
    damping : float
        Viscous storey damping (N s/m).
    name : str
    """

    mass: float
    storey: BoucWenStorey
    damping: float = 0.0
    name: str = "yielding"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"YieldingPayload.mass must be a positive mass in kg, got {self.mass!r}")
        if not isinstance(self.storey, BoucWenStorey):
            raise ValueError("YieldingPayload.storey must be an rths.structures.hysteresis.BoucWenStorey")
        if not (np.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"YieldingPayload.damping must be >= 0 (N s/m), got {self.damping!r}")

    @property
    def n(self) -> int:
        return 1

    def linear_part(self) -> LinearPayload:
        """The payload with the storey's linear stiffness ``alpha k0`` only."""
        s = self.storey
        return LinearPayload([[self.mass]], [[self.damping]], [[s.alpha * s.k0]], self.name)

    def initial(self) -> LinearPayload:
        """The elastic payload (stiffness ``k0``, before any yielding)."""
        return LinearPayload([[self.mass]], [[self.damping]], [[self.storey.k0]], self.name)


def yielding_storey(mass: float = 150.0, frequency_hz: float = 2.5, zeta: float = 0.02,
                    alpha: float = 0.1, yield_drift: float = 2.0e-3, n: float = 2.0) -> YieldingPayload:
    """A one-storey Bouc-Wen structure: elastic frequency ``frequency_hz``, yield drift ``yield_drift``.

    ``k0 = m (2 pi f)^2``, ``A = 1``, ``beta = gamma = 0.5`` (so ``z`` saturates at 1 and the
    storey yields at ``k0 dy``), sharpness ``n``; viscous damping ``2 zeta sqrt(k0 m)``.
    """
    k0 = mass * (2 * np.pi * frequency_hz) ** 2
    storey = BoucWenStorey(k0, alpha, yield_drift, A=1.0, beta=0.5, gamma=0.5, n=n)
    return YieldingPayload(mass, storey, 2 * zeta * float(np.sqrt(k0 * mass)))


def _bare() -> LinearPayload:
    return LinearPayload.bare()


#: payload name -> factory (the names of a test definition's ``payload`` field)
PAYLOADS = {"bare": _bare, "two_storey": two_storey_building, "yielding": yielding_storey}


def payload(name: str):
    """The payload called ``name`` (``bare``, ``two_storey`` or ``yielding``; ``-`` works for ``_``)."""
    key = str(name).strip().lower().replace("-", "_")
    if key not in PAYLOADS:
        raise ValueError(f"payload must be one of {', '.join(PAYLOADS)}, got {name!r}")
    return PAYLOADS[key]()


# ---------------------------------------------------------------------------------------------
# the linear system: actuator + platform + payload
# ---------------------------------------------------------------------------------------------
def _assemble(table: TableParams, pay: LinearPayload):
    """Continuous ``A, B, B_r, C`` of the table with a linear payload (absolute coordinates).

    States ``[Q, Q', f, x_t, x_1..x_n, v_t, v_1..v_n]``; input ``u`` (``B``); ``B_r`` is the
    input of a force pair ``r`` acting ``+r`` on the table and ``-r`` on floor 1 (a storey force
    not in ``K``); outputs ``C``: table displacement, actuator force, table velocity, table
    acceleration, then the floors' absolute accelerations.
    """
    p = table.actuator
    n = pay.n
    nd = n + 1
    M = np.zeros((nd, nd))
    C = np.zeros((nd, nd))
    K = np.zeros((nd, nd))
    M[0, 0], C[0, 0], K[0, 0] = table.mass, table.damping, table.stiffness
    if n:
        T = np.hstack([-np.ones((n, 1)), np.eye(n)])  # drifts y = T x
        M[1:, 1:] = pay.M
        C += T.T @ pay.C @ T
        K += T.T @ pay.K @ T
    Minv = np.linalg.inv(M)
    ns = 3 + 2 * nd
    ix, iv = 3, 3 + nd
    A = np.zeros((ns, ns))
    A[0, 1] = 1.0
    A[1, 0], A[1, 1] = -p.b2, -p.b1
    A[1, ix] = -p.a1b0
    A[1, 2] = -p.a1b0 * table.pressure_feedback
    A[2, 0], A[2, 2], A[2, iv] = 1.0, -p.a3, -p.a2
    A[ix:iv, iv:] = np.eye(nd)
    A[iv:, 2] = Minv[:, 0]
    A[iv:, ix:iv] = -Minv @ K
    A[iv:, iv:] = -Minv @ C
    B = np.zeros((ns, 1))
    B[1, 0] = p.a1b0 * p.gain
    pair = np.zeros(nd)
    if n:
        pair[0], pair[1] = 1.0, -1.0
    Br = np.zeros((ns, 1))
    Br[iv:, 0] = Minv @ pair
    out = np.zeros((4 + n, ns))
    out[0, ix] = 1.0
    out[1, 2] = 1.0
    out[2, iv] = 1.0
    out[3] = A[iv]
    out[4:] = A[iv + 1:]
    return A, B, Br, out


def _discretise(A: np.ndarray, inputs: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold ``(Ad, Bd)`` by ``expm`` of the augmented matrix, balanced first.

    Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed., §4.3; the
    diagonal balancing (Parlett & Reinsch 1969) matters because the states span many orders of
    magnitude (``Q`` ~ 1e13 ``x``), as in :class:`~rths.emulator.transfer_system.LinearTransferSystem`.
    """
    m, k = A.shape[0], inputs.shape[1]
    aug = np.zeros((m + k, m + k))
    aug[:m, :m] = A * dt
    aug[:m, m:] = inputs * dt
    balanced, (scale, _) = matrix_balance(aug, permute=False, separate=True)
    phi = expm(balanced) * scale[:, None] / scale[None, :]
    return phi[:m, :m].copy(), phi[:m, m:].copy()


def _first_order_hold(A: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(G0, G1)`` of an input ramping from ``r0`` to ``r1`` over one sample.

    ``s1 = Ad s0 + G0 r0 + G1 (r1 - r0)``: ``expm`` of ``[[A, b, 0], [0, 0, 1/T], [0, 0, 0]] T``
    (Franklin, Powell & Workman, §6.3.2, the triangle hold).
    """
    m = A.shape[0]
    aug = np.zeros((m + 2, m + 2))
    aug[:m, :m] = A * dt
    aug[:m, m] = b[:, 0] * dt
    aug[m, m + 1] = 1.0
    balanced, (scale, _) = matrix_balance(aug, permute=False, separate=True)
    phi = expm(balanced) * scale[:, None] / scale[None, :]
    return phi[:m, m].copy(), phi[:m, m + 1].copy()


def _check_dt(dt) -> float:
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive sample period in seconds, got {dt!r}")
    return float(dt)


class _TableBase(TransferSystem):
    """Shared state access: ``state = [Q, Q', f, x_t, x_1.., v_t, v_1..]``."""

    n_actuators = 1

    def _init_linear(self, table: TableParams, pay: LinearPayload, dt: float) -> None:
        if not isinstance(table, TableParams):
            raise ValueError(f"table must be an rths.emulator.shake_table.TableParams, got {type(table).__name__}")
        self.table = table
        self.dt = _check_dt(dt)
        self._A, self._B, self._Br, self._C = _assemble(table, pay)
        self.n_floors = pay.n
        self._ix, self._iv = 3, 4 + pay.n
        self.Ad, self.Bd = _discretise(self._A, self._B, self.dt)

    def continuous_state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous ``(A, B, C, D)`` of the linear part, input the command ``u`` (m).

        Outputs: table displacement, actuator force, table velocity, table acceleration, then
        each floor's absolute acceleration.  ``control.ss(*ts.continuous_state_space())``.
        """
        return self._A.copy(), self._B.copy(), self._C.copy(), np.zeros((self._C.shape[0], 1))

    @property
    def state(self) -> np.ndarray:
        return self._s.copy()

    @property
    def displacement(self) -> float:
        return float(self._s[self._ix])

    @property
    def velocity(self) -> float:
        return float(self._s[self._iv])

    @property
    def force(self) -> float:
        return float(self._s[2])

    @property
    def payload_drift(self) -> np.ndarray:
        """Floor displacements relative to the table (m)."""
        s = self._s
        return s[self._ix + 1:self._iv] - s[self._ix]


class LinearShakeTable(_TableBase):
    """The shake table with a linear payload, discretised exactly (zero-order hold).

    Parameters
    ----------
    payload : LinearPayload
        The specimen (:meth:`LinearPayload.bare` for none).
    table : TableParams
    dt : float
        Sample period (s).

    Examples
    --------
    >>> ts = LinearShakeTable(two_storey_building())
    >>> x, f = ts.step(1e-3)
    >>> a_table = ts.acceleration
    """

    def __init__(self, payload: LinearPayload | None = None, table: TableParams = TABLE_PARAMS,
                 dt: float = 1 / 4096) -> None:
        pay = LinearPayload.bare() if payload is None else payload
        if not isinstance(pay, LinearPayload):
            raise ValueError("payload must be a LinearPayload (use YieldingShakeTable for a YieldingPayload)")
        self.payload = pay
        self._init_linear(table, pay, dt)
        step = np.hstack([self.Ad, self.Bd])
        # one product gives the next state and the table acceleration at the end of the sample
        self._M = np.vstack([step, self._C[3] @ step])
        self.reset()

    def reset(self) -> None:
        self._z = np.zeros(self._M.shape[1])
        self._s = self._z[:-1]
        self._a = 0.0

    def step(self, u) -> tuple[float, float]:
        """Hold ``u`` (m) for one sample; return the table's true ``(x, f)`` at its end."""
        z = self._z
        z[-1] = u
        out = self._M @ z
        z[:-1] = out[:-1]
        self._a = out.item(-1)
        return out.item(self._ix), out.item(2)

    @property
    def acceleration(self) -> float:
        """Absolute acceleration of the platform (m/s^2): what the table accelerometer reads."""
        return self._a

    @property
    def payload_acceleration(self) -> np.ndarray:
        """Absolute floor accelerations (m/s^2)."""
        return self._C[4:] @ self._s


class YieldingShakeTable(_TableBase):
    """The shake table carrying a yielding (Bouc-Wen) storey.

    The linear part (actuator, platform, floor mass, storey damping and the storey's linear
    stiffness ``alpha k0``) is discretised exactly; the hysteretic storey force
    ``r = (1 - alpha) k0 dy z`` enters as an input that ramps linearly over the sample (first-order
    hold).  Each sample: predict the state with ``r`` extrapolated linearly, advance the Bouc-Wen
    storey to the predicted drift (:meth:`BoucWenStorey.trial`), correct the state with that end
    force, then commit the storey (:meth:`BoucWenStorey.step`) at the corrected drift.  At 1 kHz
    this agrees with an adaptive solution of the whole ODE to 4e-5 of the peaks.

    Parameters
    ----------
    payload : YieldingPayload
    table : TableParams
    dt : float
    """

    def __init__(self, payload: YieldingPayload | None = None, table: TableParams = TABLE_PARAMS,
                 dt: float = 1 / 4096) -> None:
        pay = yielding_storey() if payload is None else payload
        if not isinstance(pay, YieldingPayload):
            raise ValueError("payload must be a YieldingPayload (use LinearShakeTable for a linear one)")
        self.payload = pay
        self.storey = pay.storey
        self._init_linear(table, pay.linear_part(), dt)
        self._G0, self._G1 = _first_order_hold(self._A, self._Br, self.dt)
        self._acc = self._C[3].copy()
        self._acc_r = self._Br[self._iv].item()
        self._acc1 = self._C[4].copy()
        self._acc1_r = self._Br[self._iv + 1].item()
        self.reset()

    def reset(self) -> None:
        self._s = np.zeros(self.Ad.shape[0])
        self.storey.reset()
        self._r = self._r_prev = 0.0
        #: largest |drift| / yield drift since reset (the ductility demand)
        self.peak_ductility = 0.0

    def _drift(self, s: np.ndarray) -> float:
        return float(s[self._ix + 1] - s[self._ix])

    def step(self, u) -> tuple[float, float]:
        """Hold ``u`` (m) for one sample; return the table's true ``(x, f)`` at its end."""
        base = self.Ad @ self._s + self.Bd[:, 0] * float(u) + self._G0 * self._r
        r0 = self._r
        r1 = 2.0 * r0 - self._r_prev  # linear extrapolation
        s = base + self._G1 * (r1 - r0)
        _, z = self.storey.trial(self._drift(s))
        r1 = self.storey.hysteretic_force(z)  # one correction: a second changes nothing at 1 kHz
        s = base + self._G1 * (r1 - r0)
        drift = self._drift(s)
        self.storey.step(drift)
        self._r_prev, self._r = r0, self.storey.hysteretic_force()
        mu = abs(drift) / self.storey.dy
        if mu > self.peak_ductility:
            self.peak_ductility = mu
        self._s = s
        return float(s[self._ix]), float(s[2])

    @property
    def hysteretic_force(self) -> float:
        """The storey's hysteretic force ``(1 - alpha) k0 dy z`` (N)."""
        return self._r

    @property
    def acceleration(self) -> float:
        """Absolute acceleration of the platform (m/s^2): what the table accelerometer reads."""
        return float(self._acc @ self._s) + self._acc_r * self._r

    @property
    def payload_acceleration(self) -> np.ndarray:
        """Absolute floor acceleration (m/s^2), as a 1-element array."""
        return np.array([float(self._acc1 @ self._s) + self._acc1_r * self._r])


def make_shake_table(pay="bare", table: TableParams = TABLE_PARAMS, dt: float = 1 / 4096) -> _TableBase:
    """The transfer system of a table carrying ``pay`` (a payload object or its name)."""
    obj = payload(pay) if isinstance(pay, str) else pay
    if isinstance(obj, YieldingPayload):
        return YieldingShakeTable(obj, table, dt)
    return LinearShakeTable(obj, table, dt)


# ---------------------------------------------------------------------------------------------
# the setup with a table accelerometer
# ---------------------------------------------------------------------------------------------
class ShakeTableSetup(EmulatedSetup):
    """:class:`~rths.emulator.setup.EmulatedSetup` plus the table accelerometer.

    ``xm, fm = step(ctrl)`` as for every setup; after it, ``am`` holds the measured table
    acceleration (true acceleration plus band-limited noise, through the accelerometer's A/D)
    and ``true_a`` the noise-free one, at the same instant as ``xm``.

    Parameters
    ----------
    transfer_system : LinearShakeTable or YieldingShakeTable
    adc_a : Converter
        Accelerometer A/D.
    noise_a : BandLimitedNoise
        Accelerometer noise.
    **kwargs
        The converters, noise, limits and switches of :class:`EmulatedSetup`.
    """

    def __init__(self, transfer_system: TransferSystem, *, adc_a: Converter, noise_a: BandLimitedNoise,
                 **kwargs) -> None:
        if not isinstance(adc_a, Converter):
            raise ValueError(f"adc_a must be a Converter, got {type(adc_a).__name__}")
        if not isinstance(noise_a, BandLimitedNoise):
            raise ValueError(f"noise_a must be a BandLimitedNoise, got {type(noise_a).__name__}")
        if transfer_system.n_actuators != 1:
            raise ValueError("a ShakeTableSetup drives one actuator")
        self.adc_a, self.noise_a = adc_a, noise_a
        super().__init__(transfer_system, **kwargs)

    def reset(self, period: float = 0.0) -> None:
        super().reset(period)
        self.noise_a.reset()
        self.am = self.true_a = 0.0
        self._adc_a = self.adc_a.quantize if self.quantize else (lambda v: v)
        self._na = self.noise_a.next if self.noise else (lambda: 0.0)

    def step(self, ctrl):
        """Command ``ctrl`` (m) for one sample; return ``(xm, fm)``; ``am`` is updated too."""
        if self.void:
            return self._last
        out = super().step(ctrl)
        self.true_a = a = self.transfer_system.acceleration
        self.am = self._adc_a(a + self._na())
        return out


def shake_table_setup(pay="bare", *, table: TableParams = TABLE_PARAMS, dt: float = 1 / 4096,
                      seed=0, noise: bool = True, quantize: bool = True,
                      limits: Limits = TABLE_LIMITS, accel_noise_rms: float = ACCEL_NOISE_RMS,
                      adc_a: Converter | None = None,
                      transfer_system: TransferSystem | None = None) -> ShakeTableSetup:
    """The shake table's experimental setup: the benchmark's measurement chain plus an accelerometer.

    Displacement, force and command converters and their noise are those of
    :func:`rths.emulator.setup.benchmark_setup` (with the same seed the same noise sequences);
    the accelerometer has an 18-bit A/D over +/-4 g (LSB 3.0e-4 m/s^2) and noise of RMS
    ``accel_noise_rms`` from a third stream spawned from ``seed``.

    Parameters
    ----------
    pay : str or payload
        ``"bare"``, ``"two_storey"``, ``"yielding"``, or a payload object.
    table : TableParams
    dt : float
    seed : int or None
    noise, quantize : bool
    limits : Limits
        Default :data:`TABLE_LIMITS`.
    accel_noise_rms : float
        Accelerometer noise RMS (m/s^2).
    adc_a : Converter, optional
        The accelerometer's A/D (default 18 bits over +/-4 g).
    transfer_system : TransferSystem, optional
        Use this physics instead of ``make_shake_table(pay, table, dt)``.
    """
    ts = make_shake_table(pay, table, dt) if transfer_system is None else transfer_system
    sx, sf, sa = np.random.SeedSequence(seed).spawn(3)
    return ShakeTableSetup(
        ts,
        adc_a=Converter(18, FULL_SCALE_V, ACCEL_M_PER_S2_PER_V) if adc_a is None else adc_a,
        noise_a=BandLimitedNoise(accel_noise_rms, sa),
        dac=Converter(18, FULL_SCALE_V, DISPLACEMENT_M_PER_V),
        adc_x=Converter(18, FULL_SCALE_V, DISPLACEMENT_M_PER_V),
        adc_f=Converter(20, 15.2, FORCE_N_PER_V),
        noise_x=BandLimitedNoise(NOISE_RMS_X, sx),
        noise_f=BandLimitedNoise(NOISE_RMS_F, sf),
        limits=limits, quantize=quantize, noise=noise,
    )
