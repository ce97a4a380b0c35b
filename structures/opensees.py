"""An OpenSees model (an openseespy script) as the numerical substructure of a hybrid test.

Structural labs model their structures in OpenSees (McKenna, Fenves & Scott 2000); OpenFresco
(Schellenberg, Mahin & Fenves 2009) and UI-SimCor bring such a model into a hybrid test.  Here the
lab's openseespy script builds the model (nodes, elements, materials, masses, damping) and rths
adds what the hybrid test needs:

- the ground motion: a ``UniformExcitation`` pattern on a ``Path`` time series of the record
  sampled at the test's step, so that OpenSees forms ``-M iota a_g`` from the masses it assembled
  (nodal and element masses alike), plus the inertial load ``-M_e iota_e a_g`` of the
  experimental substructure's mass at the interface DOFs, which the specimen on the laboratory
  floor does not feel and the numerical side must carry (the built-in models do the same with
  ``-M_r iota a_g``, ``M_r = M_n + M_e``);
- the measured restoring force at the interface DOFs: a ``Plain`` pattern on a ``Constant``
  series holding one nodal load per interface node, whose entries are OpenSees *parameters*
  updated with ``updateParameter`` every step (0.2-0.3 us a call, measured in
  ``bench/opensees_step.py``; removing and re-adding the load pattern costs 1-5 us); the load is
  ``-r``, since rths writes ``M a + C v + K x + Gamma r = p``;
- the analysis objects the script did not define: the integrator named in the test definition
  (or the script's own transient one, or Newmark's average acceleration), with ``Linear`` for the
  explicit schemes and ``Newton`` with a ``NormDispIncr`` test for the implicit ones,
  ``Transformation`` constraints, ``RCM`` numbering and a ``BandGeneral`` system;
- one step of the hybrid loop: apply ``r``, ``analyze(1, dt)``, return the displacement, velocity
  and acceleration of the interface DOFs (the *trial*).  A failed ``analyze`` raises
  :class:`OpenSeesAnalysisError` naming the step, the time and OpenSees's own reason; the model is
  left unusable until :meth:`OpenSeesSubstructure.reset`, never in a silently wrong state.

The step follows rths's timing (:mod:`rths.structures.substructure`): ``step(k, r)`` advances from
``t_{k-1}`` to ``t_k`` with the force ``r`` measured at the end of step ``k - 1`` held over the
step, as the built-in integrators take it.  OpenSees applies a step's loads where its scheme
closes equilibrium, so with the same integrator the OpenSees model and the built-in one compute
the same recurrence: Newmark and HHT equilibrate at ``t_k`` with the held force (HHT at
``t_{k-1} + alpha dt``, where the ``Path`` series interpolates the load linearly as rths's HHT
does), CentralDifference at ``t_{k-1}``, where the force measured at ``x_{k-1}`` belongs.  The
explicit schemes that predict the displacement first and close equilibrium at the end of the step
(NewmarkExplicit, HHTExplicit, AlphaOS, KRAlphaExplicit) cannot use that force for ``x_k``: their
``x_k`` is the built-in explicit scheme's with the force of one step earlier (shown for
NewmarkExplicit in the tests).  For an explicit scheme in a real-time test prefer
CentralDifference.

Initial state: rths starts every test at rest in equilibrium, ``a_0 = M^-1 p_0``; OpenSees's
transient integrators start from the committed acceleration (zero).  When the record does not
start at zero, rths first takes one step of ``1e-6 dt`` (after which the acceleration satisfies
equilibrium to O(1e-6 dt)) and sets the clock back to zero.  OpenSees's CentralDifference also
assumes ``x_-1 = x_0`` (it says so on its first step), which is rths's ``cdm`` start only when the
initial acceleration is zero.

openseespy keeps **one global domain per process**: one :class:`OpenSeesSubstructure` may be live
at a time (a second one raises until the first is closed or garbage collected), and nothing else
in the process may call ``ops.wipe()`` while it runs.  Run two OpenSees substructures in two
processes.

The script runs with ``runpy`` in a freshly wiped domain, with ``__name__`` set to
``"rths_opensees_model"``, so a lab's script may keep its own stand-alone analysis under
``if __name__ == "__main__":``.  A script that runs a gravity analysis must end it with
``ops.loadConst("-time", 0.0)``, as OpenSees users do before a dynamic analysis.

openseespy is an optional dependency: ``pip install -e '.[opensees]'``; its Linux wheel needs the
Debian packages ``libblas3`` and ``liblapack3``.

References
----------
.. [1] F. McKenna, G. L. Fenves and M. H. Scott, "Open System for Earthquake Engineering
   Simulation", University of California, Berkeley, 2000; M. Zhu, F. McKenna and M. H. Scott,
   "OpenSeesPy: Python library for the OpenSees finite element framework", SoftwareX 7, 6-11, 2018.
.. [2] A. Schellenberg, S. Mahin and G. Fenves, "Advanced implementation of hybrid simulation",
   PEER report 2009/104, 2009.
.. [3] N. M. Newmark, "A method of computation for structural dynamics", J. Eng. Mech. Div.
   85(EM3), 67-94, 1959; H. M. Hilber, T. J. R. Hughes and R. L. Taylor, "Improved numerical
   dissipation for time integration algorithms in structural dynamics", Earthquake Eng. Struct.
   Dyn. 5, 283-292, 1977.
"""

from __future__ import annotations

import contextlib
import runpy
import sys
import traceback
import weakref
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rths.errors import RthsError, UserError
from rths.structures.opensees_integrators import (
    CANONICAL_INTEGRATORS,
    DEFAULT_INTEGRATOR,
    DEFAULT_TEST,
    OPENSEES_INTEGRATORS,
    STATIC_INTEGRATORS,
    resolve_integrator,
)

__all__ = ["INSTALL_HINT", "OpenSeesAnalysisError", "OpenSeesSubstructure", "import_opensees"]

#: what to do when openseespy cannot be imported
INSTALL_HINT = "install with pip install -e '.[opensees]' and apt-get install libblas3 liblapack3"

#: ``__name__`` of the model script while rths runs it
SCRIPT_RUN_NAME = "rths_opensees_model"

#: tags of rths's own time series and load patterns (ground motion, specimen inertia, measured
#: force), far above a script's usual 1, 2, 3 ...; the measured-force parameters follow
_TAG_BASE = 1_900_000_000
_TS_GROUND, _TS_FORCE = _TAG_BASE + 1, _TAG_BASE + 2
_PAT_GROUND, _PAT_INERTIA, _PAT_FORCE = _TAG_BASE + 1, _TAG_BASE + 2, _TAG_BASE + 3
_PARAM_BASE = _TAG_BASE + 100

#: the first step that brings the initial acceleration into equilibrium, as a fraction of dt
_SETTLE_FRACTION = 1e-6


# --------------------------------------------------------------------------------------------
# openseespy
# --------------------------------------------------------------------------------------------
def import_opensees():
    """Import ``openseespy.opensees``, or raise one clear line saying how to install it.

    openseespy's wrapper turns the dynamic loader's error (a missing ``libblas.so.3`` on a
    machine without the Debian package ``libblas3``) into "Failed to import openseespy on
    Linux."; the original error is still in the exception chain, and is quoted here.

    Raises
    ------
    rths.errors.UserError
        When openseespy is not installed or its native library does not load.
    """
    try:
        import openseespy.opensees as ops
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.split(".")[0] == "openseespy":
            raise UserError(f"openseespy is not installed: {INSTALL_HINT}") from None
        raise UserError(f"openseespy cannot be imported ({exc}): {INSTALL_HINT}") from None
    except (ImportError, RuntimeError, OSError) as exc:
        raise UserError(f"openseespy cannot load its native library ({_root_cause(exc)}): "
                        f"{INSTALL_HINT}") from None
    return ops


def _root_cause(exc: BaseException) -> str:
    """The innermost error of an exception chain (the loader's message), as one line."""
    seen = set()
    while (exc.__cause__ or exc.__context__) is not None and id(exc) not in seen:
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


class OpenSeesAnalysisError(RthsError, RuntimeError):
    """OpenSees could not advance the model one step (no convergence, a singular system).

    Attributes
    ----------
    step : int
        The step that failed (``t_{step}`` was not reached).
    time : float
        The time it should have reached (s).
    reason : str
        What OpenSees printed, on one line.
    """

    def __init__(self, step: int, time: float, reason: str) -> None:
        self.step, self.time, self.reason = step, time, reason
        super().__init__(f"OpenSees analysis failed at step {step} (t = {time:.6g} s): {reason}; "
                         f"the model state is not advanced (reset() starts the test again)")


class _Capture:
    """Collects what OpenSees writes (it writes through ``sys.stderr``) to quote it in errors."""

    def __init__(self) -> None:
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        pass

    def take(self) -> str:
        text = "".join(self.parts)
        self.parts.clear()
        return text


@contextlib.contextmanager
def _captured(echo: bool = True) -> Iterator[_Capture]:
    """Capture ``sys.stderr``; on leaving, pass what was captured on (``echo``) unless an error
    consumed it."""
    cap = _Capture()
    real = sys.stderr
    sys.stderr = cap
    try:
        yield cap
    finally:
        sys.stderr = real
        text = cap.take()
        if echo and text:
            real.write(text)


def _one_line(text: str) -> str:
    """OpenSees's messages on one line, without its closing "analyze failed" boilerplate."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    lines = [ln for ln in lines if not ln.startswith("OpenSees > analyze failed")]
    return " ".join(lines) or "OpenSees gave no reason"




# --------------------------------------------------------------------------------------------
# the model script
# --------------------------------------------------------------------------------------------
#: analysis commands whose last call in the script rths keeps (a wipeAnalysis forgets them)
_ANALYSIS_COMMANDS = ("constraints", "numberer", "system", "test", "algorithm", "integrator",
                      "analysis")


@contextlib.contextmanager
def _recording_analysis(ops) -> Iterator[dict[str, tuple]]:
    """Record the analysis commands a script issues (``ops.integrator(...)`` etc.).

    openseespy cannot be asked which integrator or algorithm is defined, so while the script runs
    the module's analysis commands are wrapped: each call goes through unchanged and its
    arguments are kept.  ``wipe``/``wipeAnalysis`` forget what was kept.
    """
    recorded: dict[str, tuple] = {}
    originals = {name: getattr(ops, name) for name in (*_ANALYSIS_COMMANDS, "wipe", "wipeAnalysis")}

    def keeping(name):
        fn = originals[name]

        def call(*args):
            recorded[name] = args
            return fn(*args)
        return call

    def forgetting(name):
        fn = originals[name]

        def call(*args):
            recorded.clear()
            return fn(*args)
        return call

    try:
        for name in _ANALYSIS_COMMANDS:
            setattr(ops, name, keeping(name))
        for name in ("wipe", "wipeAnalysis"):
            setattr(ops, name, forgetting(name))
        yield recorded
    finally:
        for name, fn in originals.items():
            setattr(ops, name, fn)


def _run_script(ops, script: Path) -> dict[str, tuple]:
    """Run the model script in a wiped domain; return the analysis commands it issued."""
    ops.wipe()
    with _captured() as cap, _recording_analysis(ops) as recorded:
        try:
            runpy.run_path(str(script), run_name=SCRIPT_RUN_NAME)
        except SystemExit:
            raise UserError(f"model script {script} called exit(); an rths model script only "
                            f"builds the model") from None
        except Exception as exc:  # noqa: BLE001 - any error of the user's script is reported as one line
            where = _script_line(exc, script)
            said = _one_line(cap.take())
            what = said if type(exc).__name__ == "OpenSeesError" else f"{type(exc).__name__}: {exc}"
            raise UserError(f"model script {script}{where} failed: {what}") from None
    return dict(recorded)


def _script_line(exc: BaseException, script: Path) -> str:
    if isinstance(exc, SyntaxError) and exc.lineno:
        return f" line {exc.lineno}"
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if Path(f.filename) == script]
    return f" line {frames[-1].lineno}" if frames else ""


# --------------------------------------------------------------------------------------------
# the one global domain
# --------------------------------------------------------------------------------------------
_owner: weakref.ref | None = None


def _claim_domain(sub: OpenSeesSubstructure) -> None:
    global _owner
    live = _owner() if _owner is not None else None
    if live is not None and live is not sub and not live.closed:
        raise RuntimeError("openseespy keeps one model per process and another "
                           "OpenSeesSubstructure holds it: close() that one first, or run the "
                           "second in its own process")
    _owner = weakref.ref(sub)


def _release_domain(sub: OpenSeesSubstructure) -> None:
    global _owner
    if _owner is not None and _owner() is sub:
        _owner = None


# --------------------------------------------------------------------------------------------
# the substructure
# --------------------------------------------------------------------------------------------
Dof = tuple[int, int]


class OpenSeesSubstructure:
    """An openseespy model advanced by OpenSees in the hybrid loop's step interface.

    Implements :class:`rths.seams.NumericalSubstructure`: ``reset()`` builds the
    model at rest and returns the trial of step 0, ``step(k, r)`` applies the measured forces
    ``r`` (one per interface DOF, held over the step) and advances OpenSees by ``analyze(1, dt)``
    to ``t_k``.  The equation of motion is rths's ``M a + C v + K x + Gamma r = p``.

    Parameters
    ----------
    script : str or Path
        The openseespy script that builds the model (see the module notes).
    interface : sequence of (node, dof)
        The DOFs where the actuators act, one per actuator, in OpenSees's numbering (``dof``
        from 1).
    dt : float
        Step (s).
    ground_motion : GroundMotion or array_like, optional
        Ground acceleration (m/s^2): a record (resampled to ``1/dt`` by linear interpolation, as
        the built-in benchmark does) or the samples at ``dt``.  Its length is the test's
        ``n_steps``.  None: no base excitation (then give ``n_steps``).
    n_steps : int, optional
        Steps of the test; defaults to the length of the ground motion.
    integrator : dict, optional
        ``{"name": "Newmark", "gamma": 0.5, "beta": 0.25}`` (parameters by name, see
        :data:`OPENSEES_INTEGRATORS`) or ``{"name": ..., "args": [...]}`` for any other OpenSees
        integrator.  Default: the script's own transient integrator, else Newmark's average
        acceleration.
    record : sequence of (node, dof), optional
        DOFs whose displacement ``response`` carries after the interface DOFs (e.g. the other
        floors).
    ground_motion_dof : int
        Direction of the base excitation (``UniformExcitation``'s ``dir``), default 1.
    interface_mass : float, 1-D or 2-D array_like
        Mass of the experimental substructure at the interface DOFs (kg; a scalar for every
        actuator, one per actuator, or a matrix): the numerical side applies its inertial load
        ``-M_e iota_e a_g``.  Default 0.

    Attributes
    ----------
    response_dofs : list of (node, dof)
        The DOFs of ``response``: the interface DOFs, then ``record`` (without repeats).
    integrator : (str, tuple)
        The OpenSees integrator in use and its arguments, e.g. ``("Newmark", (0.5, 0.25))``.
    closed : bool
        True after :meth:`close`.

    Notes
    -----
    The script runs again at every :meth:`reset` after the first (OpenSees cannot return a
    domain to its initial state reliably, element histories included).  :meth:`equation` is
    meaningful for nodes without multi-point constraints and for retained nodes.
    """

    def __init__(self, script: str | Path, interface: Sequence[Sequence[int]], dt: float, *,
                 ground_motion=None, n_steps: int | None = None, integrator: dict | None = None,
                 record: Sequence[Sequence[int]] = (), ground_motion_dof: int = 1,
                 interface_mass=0.0) -> None:
        self._ops = import_opensees()
        self.closed = False
        self.script = Path(script).resolve()
        if not self.script.is_file():
            raise UserError(f"model script {script}: no such file")
        self.dt = _positive_dt(dt)
        self.interface = _dof_list(interface, "interface")
        if not self.interface:
            raise UserError("interface: name at least one [node, dof] where an actuator acts")
        if len(set(self.interface)) != len(self.interface):
            raise UserError(f"interface: {self.interface} names a DOF twice; one actuator per DOF")
        extra = [d for d in _dof_list(record, "record") if d not in self.interface]
        self.response_dofs = list(dict.fromkeys(self.interface + extra))
        self.n_actuators = len(self.interface)
        self.ground_motion_dof = int(ground_motion_dof)
        if self.ground_motion_dof < 1:
            raise UserError(f"ground_motion_dof must be a direction 1, 2, ..., got {ground_motion_dof!r}")
        self._ag = _ground_motion(ground_motion, self.dt)
        if n_steps is None:
            if self._ag is None:
                raise UserError("n_steps: without a ground motion give the number of steps")
            n_steps = self._ag.size
        self.n_steps = int(n_steps)
        if self.n_steps < 1 or (self._ag is not None and self.n_steps > self._ag.size):
            raise UserError(f"n_steps must lie in 1..{'' if self._ag is None else self._ag.size}, "
                            f"got {n_steps!r}")
        self._me = _interface_mass(interface_mass, self.n_actuators)
        self._integrator_spec = None if integrator is None else dict(integrator)
        if self._integrator_spec is not None:
            try:
                resolve_integrator(self._integrator_spec)
            except ValueError as exc:
                raise UserError(f"integrator: {exc}") from None
        self._one = self.n_actuators == 1
        self.aux = None  # no auxiliary device commands
        self._cap = _Capture()
        _claim_domain(self)
        self._k = -1
        self._failed: str | None = None
        try:
            self._build()
        except BaseException:
            self.close()  # a model that failed to build must not keep the domain
            raise
        self._fresh = True

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        """Wipe, run the script, add loads and analysis, settle the initial acceleration."""
        ops = self._ops
        _claim_domain(self)
        recorded = _run_script(ops, self.script)
        with _captured(echo=False) as cap:
            try:
                self._check_model(ops)
                self._add_loads(ops)
                self.integrator = self._define_analysis(ops, recorded)
            except UserError:
                raise
            except Exception as exc:  # noqa: BLE001 - OpenSeesError from a command rths issued
                raise UserError(f"model script {self.script}: OpenSees refused rths's set-up "
                                f"({_one_line(cap.take()) or exc})") from None
            warnings = cap.take()
        if "WARNING" in warnings:  # OpenSees only warns about e.g. an unknown integrator
            raise UserError(f"OpenSees refused the analysis set-up: {_one_line(warnings)}")
        if warnings:
            sys.stderr.write(warnings)
        self._settle()
        self._k = 0
        self._failed = None
        self._read_trial()

    def _check_model(self, ops) -> None:
        t = ops.getTime()
        if t != 0.0:
            raise UserError(f"model script {self.script} leaves the domain at time {t:g} s; end "
                            f"its gravity analysis with ops.loadConst('-time', 0.0)")
        nodes = set(ops.getNodeTags())
        for field_name, dofs in (("interface", self.interface), ("record", self.response_dofs)):
            for node, dof in dofs:
                if node not in nodes:
                    raise UserError(f"{field_name}: node {node} is not in the model "
                                    f"(its nodes: {_few(sorted(nodes))})")
                ndf = len(ops.nodeDisp(node))
                if not 1 <= dof <= ndf:
                    raise UserError(f"{field_name}: node {node} has DOFs 1..{ndf}, not {dof}")
        fixed = set(ops.getFixedNodes())
        for node, dof in self.interface:
            if node in fixed and dof in ops.getFixedDOFs(node):
                raise UserError(f"interface: DOF {dof} of node {node} is fixed in the model; an "
                                f"actuator needs a free DOF")
        if self._ag is not None:
            ndf = max(len(ops.nodeDisp(n)) for n in nodes) if nodes else 0
            if self.ground_motion_dof > ndf:
                raise UserError(f"ground_motion_dof {self.ground_motion_dof}: the model's nodes "
                                f"have at most {ndf} DOFs")
        clash = {_PAT_GROUND, _PAT_INERTIA, _PAT_FORCE} & set(ops.getPatterns())
        if clash:
            raise UserError(f"model script uses load pattern tag(s) {sorted(clash)}, which rths "
                            f"keeps for its own patterns")

    def _add_loads(self, ops) -> None:
        """Ground motion, the specimen's inertial load and the measured-force parameters."""
        if self._ag is not None:
            # one sample past the last step, so that the series is defined at t_N-1 however the
            # domain time rounds
            ag = self._ag[:self.n_steps + 1]
            values = np.append(ag, ag[-1]) if ag.size == self.n_steps else ag
            ops.timeSeries("Path", _TS_GROUND, "-dt", self.dt, "-values", *values.tolist())
            ops.pattern("UniformExcitation", _PAT_GROUND, self.ground_motion_dof, "-accel", _TS_GROUND)
            iota = np.array([dof == self.ground_motion_dof for _, dof in self.interface], dtype=float)
            inertial = -(self._me @ iota)
            if np.any(inertial):
                ops.pattern("Plain", _PAT_INERTIA, _TS_GROUND)
                for node, vec in self._nodal_vectors(ops, inertial).items():
                    ops.load(node, *vec)
        ops.timeSeries("Constant", _TS_FORCE)
        ops.pattern("Plain", _PAT_FORCE, _TS_FORCE)
        for node, vec in self._nodal_vectors(ops, np.zeros(self.n_actuators)).items():
            ops.load(node, *vec)
        taken = set(ops.getParamTags())
        self._params = []
        for i, (node, dof) in enumerate(self.interface):
            tag = _PARAM_BASE + i
            if tag in taken:
                raise UserError(f"model script uses parameter tag {tag}, which rths keeps for the "
                                f"measured forces")
            ops.parameter(tag, "loadPattern", _PAT_FORCE, "loadAtNode", node, dof)
            self._params.append(tag)

    def _nodal_vectors(self, ops, values: np.ndarray) -> dict[int, list[float]]:
        """Per interface node, the load vector with ``values`` at the interface DOFs."""
        out: dict[int, list[float]] = {}
        for (node, dof), v in zip(self.interface, values):
            vec = out.setdefault(node, [0.0] * len(ops.nodeDisp(node)))
            vec[dof - 1] += float(v)
        return out

    def _define_analysis(self, ops, recorded: dict[str, tuple]) -> tuple[str, tuple]:
        """The transient analysis: rths's integrator (or the script's), the script's other
        components where it gave them, defaults suited to the integrator otherwise."""
        if self._integrator_spec is not None:
            name, args, explicit = resolve_integrator(self._integrator_spec)
        elif "integrator" in recorded and str(recorded["integrator"][0]).lower() not in STATIC_INTEGRATORS:
            name, args = str(recorded["integrator"][0]), tuple(recorded["integrator"][1:])
            scheme = OPENSEES_INTEGRATORS.get(CANONICAL_INTEGRATORS.get(name.lower(), ""))
            explicit = scheme.explicit if scheme is not None else False
        else:
            name, args, explicit = DEFAULT_INTEGRATOR
        algorithm = recorded.get("algorithm", ("Linear",) if explicit else ("Newton",))
        if explicit and str(algorithm[0]).lower() != "linear":
            raise UserError(f"integrator {name} is explicit and needs ops.algorithm('Linear'); the "
                            f"model script sets algorithm {algorithm[0]!r}")
        ops.wipeAnalysis()
        ops.constraints(*recorded.get("constraints", ("Transformation",)))
        ops.numberer(*recorded.get("numberer", ("RCM",)))
        ops.system(*recorded.get("system", ("BandGeneral",)))
        ops.test(*recorded.get("test", DEFAULT_TEST))
        ops.algorithm(*algorithm)
        ops.integrator(name, *args)
        ops.analysis("Transient")
        return name, args

    def _settle(self) -> None:
        """Bring the initial acceleration into equilibrium when the record starts off zero."""
        if self._ag is None or self._ag[0] == 0.0:
            return
        ops = self._ops
        with _captured(echo=False) as cap:
            status = ops.analyze(1, _SETTLE_FRACTION * self.dt)
            said = cap.take()
        if status != 0:
            raise OpenSeesAnalysisError(0, 0.0, "the initial equilibrium step did not converge: "
                                        + _one_line(said))
        ops.setTime(0.0)

    # ------------------------------------------------------------------ step interface
    def _read_trial(self) -> None:
        ops = self._ops
        x = [ops.nodeDisp(n, d) for n, d in self.response_dofs]
        self._x = np.array(x)
        if self._one:
            n, d = self.interface[0]
            self._trial = (x[0], ops.nodeVel(n, d), ops.nodeAccel(n, d))
        else:
            m = self.n_actuators
            self._trial = (np.array(x[:m]), np.array([ops.nodeVel(n, d) for n, d in self.interface]),
                           np.array([ops.nodeAccel(n, d) for n, d in self.interface]))

    @property
    def response(self) -> np.ndarray:
        """Displacement of :attr:`response_dofs` (a fresh array each step)."""
        return self._x

    @property
    def time(self) -> float:
        """OpenSees's domain time (s)."""
        return self._ops.getTime()

    def reset(self):
        """Rebuild the model at rest (the script runs again); return the trial of step 0."""
        self._check_open()
        if not self._fresh:
            self._build()
        self._fresh = False
        return self._trial

    def step(self, k: int, r):
        """Apply the measured forces ``r`` and advance OpenSees to ``t_k``; return trial ``k``.

        Raises
        ------
        OpenSeesAnalysisError
            When ``analyze`` fails (the step, the time and OpenSees's reason).
        ValueError
            When ``k`` does not follow the last step, or ``r`` has the wrong size.
        """
        if self._failed is not None or k != self._k + 1:
            self._refuse_step(k)
        self._fresh = False
        ops = self._ops
        if self._one:
            ops.updateParameter(self._params[0], -float(r))
        else:
            r = np.asarray(r, dtype=float).reshape(-1)
            if r.size != self.n_actuators:
                raise ValueError(f"r must have {self.n_actuators} entries (one per actuator), got {r.size}")
            for tag, ri in zip(self._params, r.tolist()):
                ops.updateParameter(tag, -ri)
        cap = self._cap
        real, sys.stderr = sys.stderr, cap
        try:
            status = ops.analyze(1, self.dt)
        finally:
            sys.stderr = real
        if status != 0:
            self._failed = _one_line(cap.take())
            raise OpenSeesAnalysisError(k, k * self.dt, self._failed)
        if cap.parts:
            real.write(cap.take())
        self._k = k
        self._read_trial()
        return self._trial

    def _refuse_step(self, k: int) -> None:
        self._check_open()
        if self._failed is not None:
            raise OpenSeesAnalysisError(self._k + 1, (self._k + 1) * self.dt,
                                        f"an earlier step failed ({self._failed})")
        raise ValueError(f"step({k}) after step {self._k}: an OpenSees model advances one step at "
                         f"a time (reset() starts again at 0)")

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("this OpenSeesSubstructure is closed")

    # ------------------------------------------------------------------ inspection
    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The mass, damping and stiffness matrices OpenSees assembles, in its equation order.

        Built with OpenSees's ``GimmeMCK`` integrator on a fresh copy of the model (the tangent
        at rest; Rayleigh damping included, ``modalDamping`` not); the model is rebuilt after,
        at rest.  :meth:`equation` maps a DOF to its row.
        """
        self._check_open()
        ops = self._ops
        _claim_domain(self)
        recorded = _run_script(ops, self.script)
        out = []
        with _captured(echo=False):
            ops.wipeAnalysis()
            ops.constraints(*recorded.get("constraints", ("Transformation",)))
            ops.numberer("Plain")
            ops.system("FullGeneral")
            ops.test(*DEFAULT_TEST)
            ops.algorithm("Linear")
            for m, c, kk in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
                ops.integrator("GimmeMCK", m, c, kk)
                ops.analysis("Transient")
                ops.analyze(1, 0.0)
                a = np.array(ops.printA("-ret"))
                n = int(round(np.sqrt(a.size)))
                out.append(a.reshape(n, n))
            self._equations = {node: ops.nodeDOFs(node) for node in ops.getNodeTags()}
        self._build()
        self._fresh = True
        return out[0], out[1], out[2]

    def equation(self, node: int, dof: int) -> int:
        """Row of ``(node, dof)`` in :meth:`matrices` (-1 where fixed); call after it.

        OpenSees numbers the DOFs of a node that a multi-point constraint ties to another
        (``equalDOF``, ``rigidDiaphragm``) in its own way: ask for the retained node's row.
        """
        try:
            return int(self._equations[node][dof - 1])
        except (AttributeError, KeyError, IndexError):
            raise ValueError(f"no equation for node {node} dof {dof}; call matrices() first") from None

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        """Wipe the OpenSees domain and release it for another substructure."""
        if not self.closed:
            self.closed = True
            _release_domain(self)
            with _captured(echo=False):
                self._ops.wipe()

    def __enter__(self) -> OpenSeesSubstructure:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"OpenSeesSubstructure({self.script.name!r}, interface={self.interface}, "
                f"dt={self.dt:g}, n_steps={self.n_steps}, integrator={getattr(self, 'integrator', None)})")


def _positive_dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise UserError(f"dt must be a positive number of seconds, got {dt!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise UserError(f"dt must be a positive number of seconds, got {dt!r}")
    return dt


def _dof_list(pairs, field_name: str) -> list[Dof]:
    out = []
    for p in pairs:
        try:
            node, dof = p
            if isinstance(node, bool) or isinstance(dof, bool) or int(node) != node or int(dof) != dof:
                raise TypeError
        except (TypeError, ValueError):
            raise UserError(f"{field_name}: {p!r} is not a [node, dof] pair of integers") from None
        if dof < 1:
            raise UserError(f"{field_name}: dof {dof} of node {node}: OpenSees numbers DOFs from 1")
        out.append((int(node), int(dof)))
    return out


def _few(items: list, n: int = 8) -> str:
    return ", ".join(map(str, items[:n])) + (", ..." if len(items) > n else "")


def _ground_motion(gm, dt: float) -> np.ndarray | None:
    if gm is None:
        return None
    from rths.structures.ground_motion import GroundMotion

    if isinstance(gm, GroundMotion):
        gm = gm.accel if abs(gm.dt - dt) <= 1e-12 * dt else gm.resampled(1.0 / dt).accel
    a = np.array(gm, dtype=float).reshape(-1)
    if a.size < 1 or not np.all(np.isfinite(a)):
        raise UserError("ground_motion must be finite accelerations in m/s^2 (at least one sample)")
    return a


def _interface_mass(value, n: int) -> np.ndarray:
    m = np.array(value, dtype=float)
    if m.ndim == 0:
        m = np.full(n, float(m))
    if m.ndim == 1:
        if m.size != n:
            raise UserError(f"interface_mass has {m.size} entries for {n} interface DOF(s)")
        m = np.diag(m)
    if m.shape != (n, n) or not np.all(np.isfinite(m)):
        raise UserError(f"interface_mass must be a scalar, {n} values or a {n}x{n} matrix in kg")
    return m
