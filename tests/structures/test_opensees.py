"""OpenSees models as numerical substructures (rths.structures.opensees).

Each result is checked against something independent of rths's OpenSees wrapper: closed forms of
the integrators' discrete free vibration (Hilber & Hughes 1978), scipy's exact response of the
continuous system, closed-form storey stiffnesses and frequencies, rths's own built-in
integrators stepped with the same force history, and the built-in case-1 hybrid run.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rths.errors import UserError
from rths.structures.opensees import INSTALL_HINT, import_opensees

try:
    import_opensees()
except UserError as exc:  # CI installs openseespy and libblas3/liblapack3; a user's clone may not
    pytest.skip(f"openseespy not usable here: {exc}", allow_module_level=True)

import scipy.linalg
import scipy.signal

from rths.seams import NumericalSubstructure
from rths.structures.benchmark import vrths_case
from rths.structures.ground_motion import elcentro
from rths.structures.integrators import make_integrator
from rths.structures.opensees import OpenSeesAnalysisError, OpenSeesSubstructure
from rths.structures.opensees_integrators import opensees_integrator
from rths.structures.opensees_spec import opensees_substructure
from rths.structures.substructure import IntegratedSubstructure

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
CASE1 = EXAMPLES / "opensees_case1.py"
DT = 1 / 4096


def _script(tmp_path: Path, body: str, name: str = "model.py") -> Path:
    path = tmp_path / name
    path.write_text("import openseespy.opensees as ops\n" + textwrap.dedent(body))
    return path


def _sdof(tmp_path: Path, m: float, k: float, c: float = 0.0) -> Path:
    return _script(tmp_path, f"""
        ops.wipe()
        ops.model("basic", "-ndm", 1, "-ndf", 1)
        ops.node(0, 0.0); ops.fix(0, 1)
        ops.node(1, 0.0); ops.mass(1, {m!r})
        ops.uniaxialMaterial("Elastic", 1, {k!r}, {c!r})
        ops.element("zeroLength", 1, 0, 1, "-mat", 1, "-dir", 1)
    """)


def _elcentro(seconds: float, start_at_zero: bool = False) -> np.ndarray:
    ag = elcentro().scaled(0.4).resampled(4096).accel[:int(seconds * 4096)]
    return np.concatenate([[0.0], ag]) if start_at_zero else np.array(ag)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ------------------------------------------------------------------------------------ import
def test_missing_openseespy_is_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "openseespy.opensees", None)
    with pytest.raises(UserError) as err:
        import_opensees()
    assert str(err.value) == f"openseespy is not installed: {INSTALL_HINT}"


def test_missing_libblas_names_the_library_and_the_fix(tmp_path):
    # This machine has libblas3, so the loader's failure is produced by a finder that refuses the
    # native module the way the dynamic loader does without it; openseespy's own wrapper (real)
    # turns it into its "Failed to import" RuntimeError, and rths must dig the cause out.
    code = textwrap.dedent("""
        import sys
        class NoBlas:
            def find_spec(self, name, path=None, target=None):
                if name == "openseespylinux.opensees":
                    raise ImportError("libblas.so.3: cannot open shared object file: No such file or directory")
        sys.meta_path.insert(0, NoBlas())
        from rths.structures.opensees import import_opensees
        from rths.errors import UserError
        try:
            import_opensees()
        except UserError as exc:
            print(exc)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert "\n" not in line
    assert "libblas.so.3: cannot open shared object file" in line and line.endswith(INSTALL_HINT)


# ------------------------------------------------------------------ closed-form free vibration
@pytest.mark.parametrize("integrator, omega_bar_dt", [
    ({"name": "Newmark", "gamma": 0.5, "beta": 0.25}, lambda W: 2 * math.atan(W / 2)),
    ({"name": "CentralDifference"}, lambda W: 2 * math.asin(W / 2)),
])
def test_sdof_free_vibration_has_the_schemes_closed_form_frequency(tmp_path, integrator, omega_bar_dt):
    """Undamped SDOF set vibrating by a one-step force pulse: afterwards every step satisfies
    x_{k+1} - 2 cos(W_bar) x_k + x_{k-1} = 0 with W_bar the scheme's apparent frequency
    (Hilber & Hughes 1978): 2 arctan(W/2) for the average acceleration, 2 arcsin(W/2) for CDM."""
    m, k, dt = 2.0, 8.0e3, 0.01           # omega = 63.2 rad/s, W = omega dt = 0.632
    W = math.sqrt(k / m) * dt
    with OpenSeesSubstructure(_sdof(tmp_path, m, k), [(1, 1)], dt, n_steps=400,
                              integrator=integrator) as sub:
        sub.reset()
        x = [sub.step(1, -100.0)[0]] + [sub.step(j, 0.0)[0] for j in range(2, 400)]
    x = np.array(x)
    c = 2 * math.cos(omega_bar_dt(W))
    residual = x[5:] - c * x[4:-1] + x[3:-2]
    assert np.max(np.abs(residual)) < 1e-10 * np.max(np.abs(x))
    assert np.max(np.abs(x)) > 1e-4  # it did vibrate


def _exact_response(M, C, K, B, u, dt):
    """scipy's exact response of M x'' + C x' + K x = B u(t), u linear between samples."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    Bs = np.vstack([np.zeros((n, B.shape[1])), Minv @ B])
    sys_ = scipy.signal.StateSpace(A, Bs, np.hstack([np.eye(n), np.zeros((n, n))]), np.zeros((n, B.shape[1])))
    t = np.arange(u.shape[0]) * dt
    _, y, _ = scipy.signal.lsim(sys_, u, t, interp=True)
    return y.reshape(len(t), n)


def test_sdof_under_ground_motion_converges_to_scipys_exact_response(tmp_path):
    """m x'' + c x' + k x = -(m + m_e) a_g: the ground motion through UniformExcitation and the
    specimen's inertia at the interface; Newmark's error is second order in dt."""
    m, me, k, zeta = 100.0, 30.0, 4.0e4 * 4 * math.pi**2 / 4e4 * 100.0, 0.05   # 2 Hz
    c = 2 * zeta * math.sqrt(k * m)
    errors = []
    for dt in (1 / 256, 1 / 512):
        t = np.arange(int(2.0 / dt) + 1) * dt
        ag = 3.0 * np.sin(2 * math.pi * 1.3 * t) * np.sin(math.pi * t / 2.0) ** 2
        with OpenSeesSubstructure(_sdof(tmp_path, m, k, c), [(1, 1)], dt, ground_motion=ag,
                                  interface_mass=me) as sub:
            sub.reset()
            x = [0.0] + [sub.step(j, 0.0)[0] for j in range(1, t.size)]
        exact = _exact_response(np.array([[m]]), np.array([[c]]), np.array([[k]]),
                                np.array([[-(m + me)]]), ag[:, None], dt)[:, 0]
        errors.append(_rel(x, exact))
    assert errors[1] < 2e-3
    assert 3.5 < errors[0] / errors[1] < 4.5   # second order


FRAME = """
    # two-storey, one-bay 2D frame: elastic columns, floors rigid in their plane (equalDOF), joints
    # held against rotation and vertical motion, so that each storey is 2 x 12 E I / h^3
    E, I, A, h, L, m = 2.0e11, 8.0e-7, 4.0e-3, 0.6, 1.0, 500.0
    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    for level in range(3):
        ops.node(10 * level + 1, 0.0, level * h)
        ops.node(10 * level + 2, L, level * h)
    ops.fix(1, 1, 1, 1); ops.fix(2, 1, 1, 1)
    ops.geomTransf("Linear", 1)
    tag = 0
    for level in (1, 2):
        for col in (1, 2):
            tag += 1
            ops.element("elasticBeamColumn", tag, 10 * (level - 1) + col, 10 * level + col, A, E, I, 1)
            ops.fix(10 * level + col, 0, 1, 1)
            ops.mass(10 * level + col, m / 2, 0.0, 0.0)
        ops.equalDOF(10 * level + 1, 10 * level + 2, 1)
    ops.rayleigh(0.4, 0.0, 0.0, 0.002)
"""


def test_linear_frame_matrices_and_frequencies_have_the_closed_form(tmp_path):
    ops = import_opensees()
    E, I, h, m = 2.0e11, 8.0e-7, 0.6, 500.0
    k = 2 * 12 * E * I / h**3
    with OpenSeesSubstructure(_script(tmp_path, FRAME), [(11, 1)], 1e-3, n_steps=10,
                              record=[(21, 1)]) as sub:
        M, C, K = sub.matrices()
        rows = [sub.equation(11, 1), sub.equation(21, 1)]
        Kc = np.array([[2 * k, -k], [-k, k]])
        assert M.shape == (2, 2)
        np.testing.assert_allclose(K[np.ix_(rows, rows)], Kc, rtol=1e-12)
        np.testing.assert_allclose(M[np.ix_(rows, rows)], m * np.eye(2), rtol=1e-12)
        np.testing.assert_allclose(C[np.ix_(rows, rows)], 0.4 * m * np.eye(2) + 0.002 * Kc, rtol=1e-12)
        w2 = ops.eigen("-fullGenLapack", 2)
    np.testing.assert_allclose(sorted(w2), [(3 - math.sqrt(5)) / 2 * k / m, (3 + math.sqrt(5)) / 2 * k / m],
                               rtol=1e-10)


def test_linear_frame_under_ground_motion_and_actuator_force_matches_scipy(tmp_path):
    """Both inputs at once, M a + C v + K x + Gamma r = -M iota a_g: a measured force r at floor
    1 (the actuator) and the ground motion; against scipy's exact response, second order."""
    E, I, h, m = 2.0e11, 8.0e-7, 0.6, 500.0
    k = 2 * 12 * E * I / h**3
    Kc = np.array([[2 * k, -k], [-k, k]])
    Mc = m * np.eye(2)
    Cc = 0.4 * Mc + 0.002 * Kc
    script = _script(tmp_path, FRAME)
    errors = []
    for dt in (1 / 512, 1 / 1024):
        t = np.arange(int(1.5 / dt) + 1) * dt
        ag = 2.0 * np.sin(2 * math.pi * 2.1 * t)
        r = 800.0 * np.sin(2 * math.pi * 5.0 * t) * t
        with OpenSeesSubstructure(script, [(11, 1)], dt, ground_motion=ag, record=[(21, 1)]) as sub:
            assert isinstance(sub, NumericalSubstructure)
            sub.reset()
            X = [sub.response]
            for j in range(1, t.size):
                # Newmark closes equilibrium at t_j with the force given for the step: give it
                # the force of t_j, which the exact reference sees there (the hybrid loop gives
                # the one measured at t_{j-1}, a delay this test is not about)
                sub.step(j, r[j])
                X.append(sub.response)
        X = np.array(X)
        u = np.column_stack([ag, r])
        B = np.column_stack([-Mc @ np.ones(2), [-1.0, 0.0]])
        exact = _exact_response(Mc, Cc, Kc, B, u, dt)
        errors.append(_rel(X, exact))
    assert errors[1] < 2e-3
    assert 3.5 < errors[0] / errors[1] < 4.5


# ------------------------------------------------------------- the benchmark's case 1 in OpenSees
def _case1(integrator, ag, **kw) -> OpenSeesSubstructure:
    return OpenSeesSubstructure(CASE1, [(1, 1)], DT, ground_motion=ag, integrator=integrator,
                                record=[(2, 1), (3, 1)], interface_mass=vrths_case(1).me, **kw)


def _builtin(name, ag, actuator_map=None, **params) -> IntegratedSubstructure:
    case = vrths_case(1)
    num = case.numerical
    return IntegratedSubstructure(make_integrator(name, num.M, num.C, num.K, DT, **params),
                                  case.load(ag), case.Gamma if actuator_map is None else actuator_map)


def test_case1_model_assembles_exactly_the_benchmarks_matrices():
    num = vrths_case(1).numerical
    with _case1(None, None, n_steps=1) as sub:
        M, C, K = sub.matrices()
        rows = [sub.equation(n, 1) for n in (1, 2, 3)]
    for got, want in ((M, num.M), (C, num.C), (K, num.K)):
        np.testing.assert_allclose(got[np.ix_(rows, rows)], want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("name, params, start_at_zero, compare", [
    ("newmark", {}, False, 3),
    ("caam", {}, False, 3),
    ("newmark", {"beta": 0.3025, "gamma": 0.6}, False, 3),
    ("hht-alpha", {"alpha": -0.1}, False, 3),
    ("cdm", {}, True, 2),    # OpenSees's CDM acceleration is a backward difference (docstring)
])
def test_case1_in_opensees_steps_like_the_builtin_integrator(name, params, start_at_zero, compare):
    """Same model, same integrator, same ground motion and the same measured-force history:
    the trial (x, v, a) of OpenSees and of rths's integrator agree to round-off."""
    ag = _elcentro(1.5, start_at_zero)
    r = 2000.0 * np.random.default_rng(1).standard_normal(ag.size)
    ref = _builtin(name, ag, **params)
    with _case1(opensees_integrator(name, **params), ag) as sub:
        a, b = [sub.reset()], [ref.reset()]
        xa, xb = [sub.response], [ref.response]
        for k in range(1, ag.size):
            a.append(sub.step(k, r[k - 1]))
            b.append(ref.step(k, r[k - 1]))
            xa.append(sub.response)
            xb.append(ref.response)
    a, b = np.array(a), np.array(b)
    for i in range(compare):
        assert _rel(a[:, i], b[:, i]) < 1e-9, ("x", "v", "a")[i]
    assert _rel(xa, xb) < 1e-9


def test_opensees_newmark_explicit_sees_the_force_one_step_later():
    """Documented behaviour: OpenSees's NewmarkExplicit closes equilibrium at the end of the step,
    so its x_k is rths's newmark-explicit x_k with the force of one step earlier."""
    ag = _elcentro(1.0, start_at_zero=True)
    r = 2000.0 * np.random.default_rng(2).standard_normal(ag.size)
    ref = _builtin("newmark-explicit", ag)
    with _case1({"name": "NewmarkExplicit", "gamma": 0.5}, ag) as sub:
        sub.reset()
        ref.reset()
        xa = [sub.step(k, r[k - 1])[0] for k in range(1, ag.size)]
        xb = [ref.step(k, r[k - 2] if k >= 2 else 0.0)[0] for k in range(1, ag.size)]
    assert _rel(xa, xb) < 1e-9


def test_two_actuators_take_and_return_arrays():
    ag = _elcentro(1.0)
    case = vrths_case(1)
    gamma = np.eye(3)[:, :2]
    r = 1000.0 * np.random.default_rng(3).standard_normal((ag.size, 2))
    ref = _builtin("newmark", ag, actuator_map=gamma)
    with OpenSeesSubstructure(CASE1, [(1, 1), (2, 1)], DT, ground_motion=ag, record=[(3, 1)],
                              interface_mass=[case.me, 0.0]) as sub:
        assert sub.n_actuators == 2 and sub.response_dofs == [(1, 1), (2, 1), (3, 1)]
        t0 = sub.reset()
        assert isinstance(t0[0], np.ndarray) and t0[0].shape == (2,)
        ref.reset()
        for k in range(1, ag.size):
            xa = sub.step(k, r[k - 1])[0]
            xb = ref.step(k, r[k - 1])[0]
        assert _rel(xa, xb) < 1e-9 and _rel(sub.response, ref.response) < 1e-9


# ---------------------------------------------------------------------------- the hybrid loop
def _pi_lead_run(numerical, params=None, seed=0):
    """numerical against the emulated benchmark setup with pi-lead, in lockstep."""
    from rths.controllers.base import make_controller
    from rths.emulator import BENCHMARK_PARAMS
    from rths.emulator.setup import benchmark_setup
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite

    params = BENCHMARK_PARAMS if params is None else params
    dt = numerical.dt
    site = LocalSite(make_controller("pi-lead", dt), benchmark_setup(params=params, dt=dt, seed=seed))
    run = run_hybrid(numerical, site)
    assert not run.void, run.void_reason
    return run


def _criteria(run, ag):
    from rths.analysis.criteria import evaluate
    from rths.emulator import BENCHMARK_PARAMS
    from rths.structures.benchmark import reference_response

    x_ref = reference_response(vrths_case(1), BENCHMARK_PARAMS, ag, DT)[:run.steps]
    return evaluate(DT, run.xd, run.xm, run.x_hybrid, x_ref, sensor_error=run.sensor_error)


def _assert_same_run(ours, builtin, ag) -> None:
    """Peak and RMS floor displacements to 1e-6 relative; criteria equal (J1, a lag in samples,
    exactly)."""
    assert ours.steps == builtin.steps
    for floor in range(3):
        xa, xb = ours.x_hybrid[:, floor], builtin.x_hybrid[:, floor]
        assert abs(np.max(np.abs(xa)) / np.max(np.abs(xb)) - 1) < 1e-6
        assert abs(np.sqrt(np.mean(xa**2)) / np.sqrt(np.mean(xb**2)) - 1) < 1e-6
    ca, cb = _criteria(ours, ag), _criteria(builtin, ag)
    assert ca["J1"] == cb["J1"]
    for key in cb:
        if cb[key] is None:   # a criterion the run cannot give (J2_true without the truth)
            assert ca[key] is None, key
            continue
        assert ca[key] == pytest.approx(cb[key], rel=1e-6, abs=1e-9), key


def test_case1_hybrid_run_with_pi_lead_equals_the_builtin_run():
    """run_hybrid with LocalSite(pi-lead, emulated benchmark setup): the OpenSees model of case 1
    and the built-in one, both with Newmark's average acceleration."""
    ag = _elcentro(5.0)
    builtin = _pi_lead_run(_builtin("newmark", ag))
    with _case1(opensees_integrator("newmark"), ag) as sub:
        ours = _pi_lead_run(sub)
    _assert_same_run(ours, builtin, ag)


@pytest.mark.parametrize("kind", ["virtual", pytest.param("udp", marks=pytest.mark.slow)])
def test_case1_in_opensees_over_the_can_wire(kind, bus_url):
    """The OpenSees model in the same loop with the actuator behind the CAN wire (real CANopen
    frames through python-can; over udp: the emulator is its own process): the criteria of the
    in-process run within converter resolution, as for the built-in model."""
    from rths.controllers.base import make_controller
    from rths.sites.lab.can_setup import open_can_setup
    from rths.sites.loop.hybrid import run_hybrid
    from rths.sites.loop.local import LocalSite

    ag = _elcentro(1.5)
    local = _pi_lead_run(_builtin("newmark", ag), seed=3)
    with open_can_setup(bus_url(kind, "opensees"), seed=3, spawn_emulator=True) as setup, \
            _case1(opensees_integrator("newmark"), ag) as sub:
        wire = run_hybrid(sub, LocalSite(make_controller("pi-lead", DT), setup))
    assert not wire.void, wire.void_reason
    cw, cl = _criteria(wire, ag), _criteria(local, ag)
    assert cl["J2"] > 1.0
    for key in ("J1", "J2", "J3", "J4", "J7"):
        assert cw[key] == pytest.approx(cl[key], abs=0.2), key


def _from_definition(path: Path, **kw):
    """The OpenSees substructure of a test definition, built as the numerical site builds it
    (rths.sites.distributed.numerical), with the specimen's mass from the definition's plant."""
    from rths.config.definition import load_test
    from rths.sites.distributed.numerical import load_ground_motion

    defn = load_test(path)
    spec = defn.structure.model_dump(by_alias=True, exclude_none=True)
    ag = load_ground_motion(defn)
    sub = opensees_substructure(spec, Path(defn.base_dir), ag, defn.dt, interface_mass=defn.plant().me, **kw)
    return defn, ag, sub


@pytest.mark.slow
def test_example_case1_toml_gives_the_builtin_case1_criteria():
    """examples/opensees_case1.toml, the whole built-in El Centro record at 4096 Hz, pi-lead:
    the criteria of `rths benchmark vrths --cases 1 --integrator newmark`."""
    from rths.experiments.vrths import run_case
    from rths.structures.ground_motion import load_record

    defn, ag, sub = _from_definition(EXAMPLES / "opensees_case1.toml")
    assert defn.structure.case == 1 and defn.experimental.setup == "emulated"
    with sub:
        assert sub.n_steps == ag.size
        ours = _pi_lead_run(sub, defn.plant(), seed=defn.experimental.seed)
    record = load_record(defn.record.name).scaled(defn.record.scale)
    builtin = run_case(1, defn.controller.name, record, rate_hz=defn.test.rate_hz, integrator="newmark",
                       seed=defn.experimental.seed)
    _assert_same_run(ours, builtin.run, ag)
    crit = _criteria(ours, ag)
    for key, value in builtin.criteria.items():
        if key in crit and crit[key] is not None:   # (J2_true needs the truth, which _criteria leaves out)
            assert crit[key] == pytest.approx(value, rel=1e-6, abs=1e-9), key


def test_the_spec_takes_the_test_definitions_structure_table(tmp_path):
    """What rths.config.definition dumps for [structure] (kind, case, an integrator name)."""
    _sdof(tmp_path, 1.0, 100.0)
    base = {"kind": "opensees", "case": 1, "opensees": "model.py", "interface": [[1, 1]]}
    for name, want in (("newmark", ("Newmark", (0.5, 0.25))), ("CentralDifference", ("CentralDifference", ())),
                       ("hht-alpha", ("HHT", (0.95,)))):
        with opensees_substructure({**base, "integrator": name}, tmp_path, None, 0.01, n_steps=3) as sub:
            assert sub.integrator == want
    with pytest.raises(UserError, match=r"\[structure\] integrator: rths integrator 'rk4' has no OpenSees"):
        opensees_substructure({**base, "integrator": "rk4"}, tmp_path, None, 0.01, n_steps=3)
    with pytest.raises(UserError, match=r"\[structure\] kind"):
        opensees_substructure({**base, "kind": "vrths"}, tmp_path, None, 0.01, n_steps=3)


# ------------------------------------------------------------------------------ failures
STEEL_SDOF = """
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(0, 0.0); ops.fix(0, 1)
    ops.node(1, 0.0); ops.mass(1, 10.0)
    ops.uniaxialMaterial("Steel02", 1, 1.0e3, 1.0e5, 0.01)
    ops.element("zeroLength", 1, 0, 1, "-mat", 1, "-dir", 1)
    ops.test("NormDispIncr", 1e-14, 2)   # too strict to converge once it yields
"""


def test_failed_convergence_names_the_step_the_time_and_the_reason(tmp_path):
    with OpenSeesSubstructure(_script(tmp_path, STEEL_SDOF), [(1, 1)], 0.01, n_steps=50) as sub:
        sub.reset()
        sub.step(1, -10.0)                 # elastic: converges
        with pytest.raises(OpenSeesAnalysisError) as err:
            for k in range(2, 50):
                sub.step(k, -5.0e3)        # far past yield
        e = err.value
        assert e.step >= 2 and e.time == pytest.approx(e.step * 0.01)
        assert "failed to converge" in e.reason and f"step {e.step}" in str(e)
        with pytest.raises(OpenSeesAnalysisError, match="an earlier step failed"):
            sub.step(e.step + 1, 0.0)
        x0 = sub.reset()                   # a new start is possible
        assert x0 == (0.0, 0.0, 0.0)
        sub.step(1, -10.0)


def test_steps_must_follow_each_other(tmp_path):
    with OpenSeesSubstructure(_sdof(tmp_path, 1.0, 100.0), [(1, 1)], 0.01, n_steps=5) as sub:
        sub.reset()
        with pytest.raises(ValueError, match=r"step\(2\) after step 0"):
            sub.step(2, 0.0)


def test_one_live_model_per_process(tmp_path):
    script = _sdof(tmp_path, 1.0, 100.0)
    first = OpenSeesSubstructure(script, [(1, 1)], 0.01, n_steps=5)
    with pytest.raises(RuntimeError, match="one model per process"):
        OpenSeesSubstructure(script, [(1, 1)], 0.01, n_steps=5)
    first.close()
    with OpenSeesSubstructure(script, [(1, 1)], 0.01, n_steps=5) as second:
        second.reset()
    with pytest.raises(RuntimeError, match="closed"):
        first.reset()


def test_script_analysis_objects_are_kept_and_a_gravity_analysis_is_allowed(tmp_path):
    script = _script(tmp_path, """
        ops.wipe()
        ops.model("basic", "-ndm", 2, "-ndf", 2)
        ops.node(1, 0.0, 0.0); ops.fix(1, 1, 1)
        ops.node(2, 0.0, 1.0); ops.mass(2, 100.0, 100.0)
        ops.uniaxialMaterial("Elastic", 1, 1.0e6)
        ops.element("truss", 1, 1, 2, 1.0e-3, 1)
        ops.element("zeroLength", 2, 1, 2, "-mat", 1, "-dir", 1)
        ops.timeSeries("Linear", 1); ops.pattern("Plain", 1, 1); ops.load(2, 0.0, -981.0)
        ops.system("BandGeneral"); ops.numberer("Plain"); ops.constraints("Plain")
        ops.integrator("LoadControl", 0.1); ops.algorithm("Newton"); ops.analysis("Static")
        ops.analyze(10)
        ops.loadConst("-time", 0.0)
        ops.integrator("HHT", 0.9)
        ops.algorithm("KrylovNewton")
    """)
    with OpenSeesSubstructure(script, [(2, 1)], 0.01, n_steps=5, record=[(2, 2)]) as sub:
        assert sub.integrator == ("HHT", (0.9,))
        sub.reset()
        assert sub.response[1] == pytest.approx(-981.0 / (1.0e-3 * 1.0e6 / 1.0), rel=1e-9)  # gravity sag
        sub.step(1, 0.0)
    with OpenSeesSubstructure(script, [(2, 1)], 0.01, n_steps=5,
                              integrator={"name": "Newmark", "gamma": 0.5, "beta": 0.25}) as sub:
        assert sub.integrator == ("Newmark", (0.5, 0.25))


@pytest.mark.parametrize("body, match", [
    ("ops.node(1, 0.0)\nops.node(1, 0.0)\n", r"model\.py line 5 failed: .*node with tag 1 already exists"),
    ("x = undefined_name\n", r"line 4 failed: NameError"),
    ("ops.node(0, 0.0)\nops.fix(0, 1)\nops.node(1, 0.0)\nops.uniaxialMaterial('Elastic', 1, 1.0)\n"
     "ops.element('zeroLength', 1, 0, 1, '-mat', 1, '-dir', 1)\nops.timeSeries('Linear', 1)\n"
     "ops.pattern('Plain', 1, 1)\nops.load(1, 1.0)\nops.integrator('LoadControl', 1.0)\n"
     "ops.analysis('Static')\nops.analyze(1)\n", r"leaves the domain at time 1 s; end .*loadConst"),
])
def test_a_bad_script_is_one_clear_line(tmp_path, body, match):
    script = _script(tmp_path, "ops.wipe()\nops.model('basic', '-ndm', 1, '-ndf', 1)\n" + body)
    with pytest.raises(UserError, match=match) as err:
        OpenSeesSubstructure(script, [(1, 1)], 0.01, n_steps=5)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("kwargs, match", [
    ({"interface": [(7, 1)]}, "interface: node 7 is not in the model"),
    ({"interface": [(1, 2)]}, "node 1 has DOFs 1..1, not 2"),
    ({"interface": [(0, 1)]}, "DOF 1 of node 0 is fixed"),
    ({"interface": [(1, 1)], "integrator": {"name": "CentralDiff"}}, "not one rths knows"),
    ({"interface": [(1, 1)], "integrator": {"name": "Nomark", "args": [1.0]}}, "unknown integrator type Nomark"),
    ({"interface": [(1, 1)], "integrator": {"name": "HHT"}}, "HHT needs alpha"),
    ({"interface": [(1, 1)], "integrator": {"name": "Newmark", "alpha": 0.5}}, "no parameter alpha"),
])
def test_wrong_interface_or_integrator_names_the_field(tmp_path, kwargs, match):
    script = _sdof(tmp_path, 1.0, 100.0)
    with pytest.raises(UserError, match=match):
        OpenSeesSubstructure(script, dt=0.01, n_steps=5, **kwargs)


def test_an_explicit_integrator_refuses_a_newton_algorithm(tmp_path):
    script = _script(tmp_path, """
        ops.wipe(); ops.model("basic", "-ndm", 1, "-ndf", 1)
        ops.node(0, 0.0); ops.fix(0, 1); ops.node(1, 0.0); ops.mass(1, 1.0)
        ops.uniaxialMaterial("Elastic", 1, 100.0); ops.element("zeroLength", 1, 0, 1, "-mat", 1, "-dir", 1)
        ops.algorithm("Newton")
    """)
    with pytest.raises(UserError, match="explicit and needs ops.algorithm"):
        OpenSeesSubstructure(script, [(1, 1)], 0.01, n_steps=5, integrator={"name": "CentralDifference"})


# ------------------------------------------------------------------- the test definition's table
@pytest.mark.parametrize("spec, match", [
    ({"opensees": "model.py", "interface": [[1, 1]], "intgrator": {}}, r"\[structure\] intgrator: unknown field"),
    ({"opensees": "model.py"}, r"\[structure\] interface: Field required \(give one \[node, dof\]"),
    ({"opensees": "model.py", "interface": [[1]]}, r"\[structure\] interface\.0"),
    ({"opensees": "model.py", "interface": [[1, 0]]}, "OpenSees numbers DOFs from 1"),
    ({"opensees": "model.py", "interface": [[1, 1]], "integrator": {"gamma": 0.5}}, "integrator needs a name"),
    ({"opensees": "model.py", "interface": [[1, 1]], "integrator": {"name": "HHT"}}, "integrator: .*HHT needs alpha"),
    ({"opensees": "missing.py", "interface": [[1, 1]]}, r"\[structure\] opensees: no such file"),
])
def test_spec_errors_name_the_field_and_the_fix(tmp_path, spec, match):
    _sdof(tmp_path, 1.0, 100.0)
    with pytest.raises(UserError, match=match) as err:
        opensees_substructure(spec, tmp_path, None, 0.01, n_steps=5)
    assert "\n" not in str(err.value)


def test_spec_builds_the_substructure(tmp_path):
    _sdof(tmp_path, 1.0, 100.0)
    spec = {"opensees": "model.py", "interface": [[1, 1]], "integrator": {"name": "newmark"}}
    with opensees_substructure(spec, tmp_path, np.zeros(20), 0.01) as sub:
        assert sub.n_steps == 20 and sub.integrator == ("Newmark", (0.5, 0.25))
        assert sub.reset() == (0.0, 0.0, 0.0)


def test_opensees_integrator_maps_rths_names():
    assert opensees_integrator("hht-alpha", alpha=-0.05) == {"name": "HHT", "alpha": 0.95}
    assert opensees_integrator("newmark") == {"name": "Newmark", "gamma": 0.5, "beta": 0.25}
    with pytest.raises(ValueError, match="no OpenSees equivalent"):
        opensees_integrator("rk4")
    with pytest.raises(ValueError, match="no parameter beta"):
        opensees_integrator("hht-alpha", beta=0.3)


# ------------------------------------------------------------------ the nonlinear steel frame
FRAME_TOML = EXAMPLES / "opensees_steel_frame.toml"


def _steel_frame(seconds: float | None = None):
    defn, ag, sub = _from_definition(FRAME_TOML, n_steps=None if seconds is None else int(seconds * 1024))
    assert defn.test.rate_hz == 1024
    return defn, sub


def test_steel_frame_carries_its_weight_after_the_gravity_analysis():
    """The script's static gravity analysis survives into the dynamic one: the base reactions
    carry the three floors' weight (closed form), and the model starts at time 0."""
    ops = import_opensees()
    _, sub = _steel_frame(seconds=0.1)
    with sub:
        sub.reset()
        assert sub.time == 0.0 and sub.integrator == ("Newmark", (0.5, 0.25))
        ops.reactions()
        vertical = ops.nodeReaction(1, 2) + ops.nodeReaction(2, 2)
        assert vertical == pytest.approx(3 * 1000.0 * 9.80665, rel=1e-9)
        assert ops.nodeReaction(1, 1) + ops.nodeReaction(2, 1) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.slow
def test_steel_frame_hybrid_run_yields_its_columns():
    """examples/opensees_steel_frame.toml end to end for the strong part of El Centro: the run is
    not void, the first-storey columns yield (the bars' yield moment fy b d^2 / 6, closed form, is
    passed and their plastic moment with hardening is not exceeded by much), the actuator stays
    inside its stroke, and the specimen behind it stays linear at its stiffness ke."""
    ops = import_opensees()
    defn, sub = _steel_frame(seconds=7.0)
    moments = []

    class Columns:  # the substructure, plus the first-storey column base moments after each step
        def __init__(self, inner):
            self.inner = inner
            self.dt, self.n_steps, self.n_actuators, self.aux = inner.dt, inner.n_steps, 1, None

        response = property(lambda self: self.inner.response)

        def reset(self):
            return self.inner.reset()

        def step(self, k, r):
            out = self.inner.step(k, r)
            moments.append(max(abs(ops.eleForce(1)[2]), abs(ops.eleForce(2)[2])))
            return out

    with sub:
        run = _pi_lead_run(Columns(sub), defn.plant())
    fy, b, d = 2.5e8, 0.015, 0.035
    my, mp = fy * b * d**2 / 6, fy * b * d**2 / 4
    assert my < max(moments) < 1.2 * mp
    assert np.max(np.abs(run.x_hybrid[:, 0])) < 7e-3            # inside the actuator's stroke
    slope = np.polyfit(run.xm[100:], run.fm[100:], 1)[0]
    assert slope == pytest.approx(defn.plant().ke, rel=0.03)
