"""The MR damper test's numerical side: the building, the semi-active law riding with its trials.

The building (:func:`building`) is the three-storey shear building of Dyke, Spencer, Sain &
Carlson (1996), scaled to the 200 kN damper: masses times 500 (49.2 t per floor) and time times 5
(the records run at their own speed and the modes are 1.09, 3.16, 4.73 Hz), with 2 % modal
damping.  The semi-active law rides with the numerical substructure
(:class:`AuxiliarySubstructure`, :class:`SemiActiveCommand`): it computes the current set-point of
step ``k`` together with trial ``k``, from the building's state at ``t_k`` and the damper force
the building was advanced with, and the loop sends it in the trial's ``aux``.

References
----------
.. [1] S. J. Dyke, B. F. Spencer Jr., M. K. Sain and J. D. Carlson, "Modeling and control of
   magnetorheological dampers for seismic response reduction", Smart Mater. Struct. 5, 565-575,
   1996.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rths.controllers.semiactive import (
    CommandShaping,
    PassiveOff,
    PassiveOn,
    design_clipped_optimal,
)
from rths.emulator.mr_damper import LARGE_SCALE_DRIVER, CurrentDriver
from rths.structures.models import LinearStructure, shear_building
from rths.structures.substructure import IntegratedSubstructure

#: Loop rate of the MR damper experiments (Hz).
RATE_HZ = 1024.0

#: The strategies of the building RTHS, in table order.
STRATEGIES = ("uncontrolled", "passive_off", "passive_on", "clipped_optimal", "clipped_optimal_shaped")

def building(zeta: float = 0.02) -> LinearStructure:
    """The three-storey building of the semi-active RTHS (module notes).

    Dyke et al. (1996): floor masses 98.3 kg, storey stiffnesses 5.16, 6.84, 6.84 x 10^5 N/m;
    scaled by 500 in mass and 5 in time: 49.15 t, 10.32, 13.68, 13.68 MN/m.
    """
    mass_scale, time_scale = 500.0, 5.0
    masses = [98.3 * mass_scale] * 3
    stiffnesses = np.array([5.16e5, 6.84e5, 6.84e5]) * mass_scale / time_scale**2
    return shear_building(masses, stiffnesses, zeta)

@dataclass
class SemiActiveResult:
    """One building run: histories (one row per step) and the figures of the table."""

    strategy: str
    dt: float
    x: np.ndarray                    # (N, 3) floor displacements relative to the ground
    accel: np.ndarray                # (N, 3) absolute floor accelerations
    xd: np.ndarray | None = None     # desired damper (actuator) displacement
    xm: np.ndarray | None = None     # measured actuator displacement
    x_true: np.ndarray | None = None  # true actuator displacement
    fm: np.ndarray | None = None     # measured damper force
    f_true: np.ndarray | None = None  # true damper force
    current_command: np.ndarray | None = None
    current: np.ndarray | None = None
    current_target: np.ndarray | None = None  # the law's target (before command shaping)
    desired_force: np.ndarray | None = None
    void: bool = False
    void_reason: str | None = None
    wall_s: float = 0.0
    metrics: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.shape[0]) * self.dt

    @property
    def drift(self) -> np.ndarray:
        """(N, 3) storey drifts."""
        return np.diff(np.column_stack([np.zeros(self.x.shape[0]), self.x]), axis=1)

def absolute_accelerations(structure: LinearStructure, gamma: np.ndarray):
    """``accel(x, v, f)``: absolute floor accelerations ``-M^-1 (K x + C v + gamma f)``."""
    Minv = np.linalg.inv(structure.M)
    mk, mc, mg = Minv @ structure.K, Minv @ structure.C, Minv @ gamma
    return lambda x, v, f: -(mk @ x + mc @ v + mg * f)

class AuxiliarySubstructure:
    """A numerical substructure whose trials carry a device command: ``aux = [command(k, sub, r)]``.

    Wraps a numerical substructure (:class:`~rths.seams.NumericalSubstructure`)
    and computes, with each trial, the auxiliary command the hybrid loop sends with it
    (:func:`rths.sites.loop.hybrid.run_hybrid` passes ``numerical.aux`` to ``set_trial``): here the MR
    damper's current set-point from a semi-active law.  ``command(k, numerical, r)`` gets the
    step, the wrapped substructure (at step ``k``) and the measured force ``r`` it was advanced
    with (0 at step 0); the commands are kept in :attr:`commands`.
    """

    def __init__(self, numerical, command: Callable) -> None:
        self.numerical = numerical
        self._command = command
        self.dt, self.n_steps, self.n_actuators = numerical.dt, numerical.n_steps, numerical.n_actuators
        self.aux = None
        self.commands: list[float] = []

    @property
    def response(self) -> np.ndarray:
        return self.numerical.response

    def _aux(self, k: int, r) -> None:
        i = float(self._command(k, self.numerical, r))
        self.commands.append(i)
        self.aux = np.array([i])

    def reset(self):
        trial = self.numerical.reset()
        self.commands = []
        self._aux(0, 0.0)
        return trial

    def step(self, k: int, r):
        trial = self.numerical.step(k, r)
        self._aux(k, r)
        return trial

class SemiActiveCommand:
    """The semi-active law in the numerical site: ``i = law.step(y, f)`` with the building's measurements.

    ``y`` = absolute floor accelerations and the damper displacement of the numerical building at
    the step (Dyke et al. 1996's sensors, :func:`~rths.controllers.semiactive.structure_measurements`),
    ``f`` the measured damper force the building was advanced with.  Records the accelerations,
    the law's target current and desired force per step.
    """

    def __init__(self, law, structure: LinearStructure, gamma: np.ndarray) -> None:
        self.law = law
        self._accel = absolute_accelerations(structure, gamma)
        self._dof = int(np.flatnonzero(gamma)[0])
        self._y = np.zeros(gamma.size + 1)
        self.accel: list[np.ndarray] = []
        self.target: list[float] = []
        self.desired_force: list[float] = []

    def __call__(self, k: int, numerical, r) -> float:
        if k == 0:
            self.law.reset()
            self.accel, self.target, self.desired_force = [], [], []
        x = numerical.response
        a = self._accel(x, numerical.integrator.v, float(r))
        self._y[:-1], self._y[-1] = a, x[self._dof]
        i = self.law.step(self._y, float(r))
        self.accel.append(a)
        # the law's own target, before command shaping changes it
        self.target.append(self.law.target if isinstance(self.law, CommandShaping) else i)
        self.desired_force.append(self.law.desired_force)
        return i

def make_law(strategy: str, dt: float, structure: LinearStructure | None = None, *,
             driver: CurrentDriver = LARGE_SCALE_DRIVER, lqg: dict | None = None):
    """The semi-active law of ``strategy`` (one of :data:`STRATEGIES` but ``uncontrolled``)."""
    i_max = driver.rated_current
    if strategy == "passive_off":
        return PassiveOff()
    if strategy == "passive_on":
        return PassiveOn(i_max)
    if strategy in ("clipped_optimal", "clipped_optimal_shaped"):
        s = structure if structure is not None else building()
        law = design_clipped_optimal(s.M, s.C, s.K, np.eye(s.ndof)[0], dt, i_max, **(lqg or {}))
        return CommandShaping(law, driver, dt) if strategy.endswith("shaped") else law
    raise ValueError(f"strategy {strategy!r}: choose one of {', '.join(STRATEGIES[1:])}")

def building_substructure(s: LinearStructure, ag: np.ndarray, dt: float, integrator: str = "rk4",
                           **params) -> IntegratedSubstructure:
    """The building as the numerical substructure: ground acceleration ``ag`` at step ``dt``, the
    damper (the interface) at the first floor."""
    from rths.structures.integrators import make_integrator

    gamma = np.eye(s.ndof)[:, :1]
    load = np.outer(ag, -s.M @ np.ones(s.ndof))
    return IntegratedSubstructure(make_integrator(integrator, s.M, s.C, s.K, dt, **params), load, gamma)

def uncontrolled_histories(s: LinearStructure, ag: np.ndarray, dt: float, integrator: str = "rk4",
                            **params) -> tuple[np.ndarray, np.ndarray]:
    """``(x, accel)``, each (N, ndof): floor displacements and absolute accelerations of the
    building without the damper."""
    num = building_substructure(s, ag, dt, integrator, **params)
    accel = absolute_accelerations(s, num.gamma[:, 0])
    n = num.n_steps
    xs, acc = np.zeros((n, s.ndof)), np.zeros((n, s.ndof))
    num.reset()
    for k in range(n):
        xs[k] = num.response
        acc[k] = accel(xs[k], num.integrator.v, 0.0)
        if k + 1 < n:
            num.step(k + 1, 0.0)
    return xs, acc
