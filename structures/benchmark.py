"""The four structural cases of the virtual RTHS benchmark (Silva et al. 2020).

The reference is a 3-storey, 2-bay steel frame condensed to its three lateral DOFs, with the same
stiffness ``Kr`` in every case, lumped floor masses ``Mr = m I`` and modal damping with the same
ratio in every mode. The experimental substructure (a single-storey specimen driven by one
actuator) sits at floor 1; the numerical substructure is the rest,

    Mn = Mr - Me,  Cn = Cr - Ce,  Kn = Kr - Ke,
    Mn a + Cn v + Kn x = -Mr iota a_g - Gamma f_e,   Gamma = e_1.

Values are those of the released MATLAB/Simulink package "RTHS code RT V23" (Silva et al. 2020, §2).

References
----------
.. [1] C. E. Silva, D. Gomez, A. Maghareh, S. J. Dyke and B. F. Spencer Jr., "Benchmark control
   problem for real-time hybrid simulation", Mech. Syst. Signal Process. 135, 106381, 2020.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rths.errors import UserError

from .models import LinearStructure, modal_damping
from .partition import Partition, earthquake_load, split
from .response import exact_response

__all__ = ["BenchmarkCase", "vrths_case", "structure_from_spec", "reference_response", "VRTHS_KR", "VRTHS_CASES",
           "SPECIMEN_ME", "SPECIMEN_KE", "SPECIMEN_ZETA"]

#: Condensed lateral stiffness of the benchmark frame, N/m (same in all four cases).
VRTHS_KR = np.array([
    [26054883.879604, -23133938.877108, 5937035.463339],
    [-23133938.877108, 32560774.18638, -14419970.777237],
    [5937035.463339, -14419970.777237, 9267275.506224],
])
VRTHS_KR.setflags(write=False)

#: case -> (floor mass in kg, modal damping ratio)
VRTHS_CASES: dict[int, tuple[float, float]] = {
    1: (1000.0, 0.05),
    2: (1100.0, 0.04),
    3: (1300.0, 0.03),
    4: (1000.0, 0.03),
}

SPECIMEN_ME = 29.13      # kg
SPECIMEN_KE = 1.19e6     # N/m (nominal; perturbed with sigma 5e4 in robustness runs)
SPECIMEN_ZETA = 0.0097   # ce = 2 zeta sqrt(me ke)


@dataclass(frozen=True, eq=False)
class BenchmarkCase:
    """One structural case of the virtual RTHS benchmark.

    Attributes
    ----------
    case : int
        1..4.
    partition : Partition
        Reference, numerical and experimental substructures; ``exp_dofs == (0,)``.
    floor_mass : float
        ``m`` in kg (``Mr = m I``).
    zeta : float
        Modal damping ratio of the reference, every mode.
    me, ce, ke : float
        Specimen mass (kg), damping (N s/m) and stiffness (N/m) at floor 1.
    iota : ndarray, shape (3,)
        Ground-motion influence vector (ones).
    Bp : ndarray, shape (3, 1)
        Load distribution ``-Mr iota``: ``p = Bp @ [a_g]`` on the numerical substructure (the
        measured specimen force enters separately as ``r = Gamma f_e``).
    """

    case: int
    partition: Partition
    floor_mass: float
    zeta: float
    me: float
    ce: float
    ke: float
    iota: np.ndarray
    Bp: np.ndarray

    @property
    def reference(self) -> LinearStructure:
        """The whole 3-DOF structure."""
        return self.partition.reference

    @property
    def numerical(self) -> LinearStructure:
        """The numerical substructure ``reference - experimental``."""
        return self.partition.numerical

    @property
    def Gamma(self) -> np.ndarray:
        """Actuator map (3 x 1), floor 1."""
        return self.partition.Gamma

    @property
    def name(self) -> str:
        """The CLI spec, ``vrths:<case>``."""
        return f"vrths:{self.case}"

    def load(self, ag: object) -> np.ndarray:
        """External load history ``p_k = -Mr iota a_g,k``, shape (N, 3)."""
        return earthquake_load(self.reference.M, self.iota, ag)


def vrths_case(n: int, ke: float | None = None, floors: tuple[int, ...] = (0,),
               added: tuple[int, ...] = ()) -> BenchmarkCase:
    """Build benchmark case ``n`` (1..4) (Silva et al. 2020, §2).

    Parameters
    ----------
    n : int
        Case number, 1..4.
    ke : float, optional
        Specimen stiffness in N/m (default the nominal 1.19e6; robustness studies perturb it).
        ``ce = 2 * 0.0097 * sqrt(me * ke)`` follows it.
    floors : tuple of int
        The floors (0-based) that carry a specimen, one actuator each, in actuator order: the
        benchmark's is floor 1, ``(0,)``, part of the frame (the numerical substructure is the
        frame less it).
    added : tuple of int
        Those of ``floors`` whose specimen is *added* to the frame (a test with several labs: a
        second specimen at floor 2, in its own lab); the structure is then the frame plus them.  The
        benchmark's frame cannot give a second specimen of the same stiffness out of its own:
        its condensed stiffness less 1.19e6 N/m at floors 1 and 2 is indefinite (smallest
        eigenvalue -8.7e4 N/m), a numerical substructure that would be unstable on its own.

    Returns
    -------
    BenchmarkCase
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) not in VRTHS_CASES:
        raise ValueError(f"benchmark case must be one of 1, 2, 3, 4, got {n!r}")
    n = int(n)
    m, zeta = VRTHS_CASES[n]
    ke = SPECIMEN_KE if ke is None else float(ke)
    if not math.isfinite(ke) or ke <= 0:
        raise ValueError(f"ke must be a positive specimen stiffness in N/m, got {ke!r}")
    Mr = m * np.eye(3)
    Kr = np.array(VRTHS_KR)
    reference = LinearStructure(Mr, modal_damping(Mr, Kr, zeta), Kr)
    me = SPECIMEN_ME
    ce = 2 * SPECIMEN_ZETA * math.sqrt(me * ke)
    floors, added = tuple(int(f) for f in floors), tuple(int(f) for f in added)
    if not set(added) <= set(floors):
        raise ValueError(f"added floors {added} must be among the specimen floors {floors}")
    if added:   # the frame with the added specimens is the whole structure
        extra = np.zeros(3)
        extra[list(added)] = 1.0
        frame = reference
        reference = LinearStructure(frame.M + me * np.diag(extra), frame.C + ce * np.diag(extra),
                                    frame.K + ke * np.diag(extra))
    one = np.eye(len(floors))
    partition = split(reference, floors, me * one, ce * one, ke * one)
    iota = np.ones(3)
    Bp = earthquake_load(reference.M, iota)[:, None]
    for a in (iota, Bp):
        a.setflags(write=False)
    return BenchmarkCase(n, partition, m, zeta, me, ce, ke, iota, Bp)


def structure_from_spec(spec: str) -> BenchmarkCase:
    """Parse a CLI structure spec: ``vrths:1`` .. ``vrths:4``.

    Raises
    ------
    ValueError
        With the accepted forms when ``spec`` is not one of them.
    """
    s = str(spec).strip().lower()
    kind, sep, arg = s.partition(":")
    if kind == "vrths" and sep and arg.strip() in {"1", "2", "3", "4"}:
        return vrths_case(int(arg))
    raise UserError(f"--structure {spec!r} not understood: use vrths:1, vrths:2, vrths:3 or "
                     f"vrths:4 (the virtual RTHS benchmark cases)")


def reference_response(case: BenchmarkCase, params, ag: np.ndarray, dt: float) -> np.ndarray:
    """Exact linear response of the whole structure with the specimen actually in the lab.

    The numerical part plus the (possibly perturbed) specimen ``params.me, ce, ke`` (mass,
    damping, stiffness; a :class:`~rths.emulator.transfer_system.ServoHydraulicParams`) at the
    experimental DOF: for the nominal plant this is the benchmark's reference structure.  With
    several experimental DOFs (several labs), ``params`` is one plant per DOF, in actuator order.
    """
    part = case.partition
    num = part.numerical
    plants = list(params) if isinstance(params, (list, tuple)) else [params] * part.Gamma.shape[1]
    if len(plants) != part.Gamma.shape[1]:
        raise ValueError(f"give one plant per experimental DOF: {part.Gamma.shape[1]} DOFs, {len(plants)} plants")
    M, C, K = num.M.copy(), num.C.copy(), num.K.copy()
    for i, p in enumerate(plants):
        gg = np.outer(part.Gamma[:, i], part.Gamma[:, i])
        M += p.me * gg
        C += p.ce * gg
        K += p.ke * gg
    return exact_response(M, C, K, -part.reference.M @ case.iota, ag, dt)
