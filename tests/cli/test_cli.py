"""The ``rths`` command line: help for every subcommand, clear errors, the benchmark JSON."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rths.cli import build_parser, main


def _subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


def test_expected_subcommands_exist():
    names = _subcommands()
    for name in ("benchmark", "simulate", "controllers"):
        assert name in names


@pytest.mark.parametrize("name", _subcommands())
def test_every_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    assert "usage: rths" in capsys.readouterr().out


def test_benchmark_vrths_help(capsys):
    with pytest.raises(SystemExit):
        main(["benchmark", "vrths", "--help"])
    out = capsys.readouterr().out
    for opt in ("--controller", "--record", "--scale", "--cases", "--perturbed", "--seed", "--rate",
                "--integrator", "--json", "--bus"):
        assert opt in out


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "rths", "controllers"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "pi-lead" in out.stdout and "none" in out.stdout


@pytest.mark.parametrize("argv,needle", [
    (["benchmark", "vrths", "--controller", "nope"], "--controller 'nope' is unknown"),
    (["benchmark", "vrths", "--cases", "1,7"], "--cases"),
    (["benchmark", "vrths", "--cases", "one"], "--cases"),
    (["benchmark", "vrths", "--integrator", "euler"], "--integrator 'euler' is unknown"),
    (["benchmark", "vrths", "--record", "/nonexistent/quake.at2"], "/nonexistent/quake.at2"),
    (["simulate", "--structure", "vrths:9"], "vrths:1"),
    (["benchmark", "vrths", "--controller", "poly-extrapolation", "--option", "tau=abc"], "--option"),
    (["benchmark", "vrths", "--seed", "-1"], "--seed"),
    (["benchmark", "vrths", "--rate", "inf"], "--rate"),
    (["benchmark", "vrths", "--rate", "3"], "--rate"),
    (["benchmark", "vrths", "--rate", "1e7"], "--rate"),
    (["benchmark", "vrths", "--cases", "1,1"], "twice"),
    (["benchmark", "vrths", "--scale", "0"], "--scale"),
    (["simulate", "--scale", "-1"], "--scale"),
    (["simulate", "--integrator", "cdm", "--rate", "100"], "unstable"),
    (["benchmark", "vrths", "--bus", "socketcan:nosuchcan7"], "no SocketCAN interface"),
    (["benchmark", "vrths", "--json", "/nonexistent/dir/out.json"], "does not exist"),
    (["emulator", "--bus", "socketcan:nosuchcan7"], "--bus socketcan:nosuchcan7: this host has no SocketCAN"),
    (["site", "emulator", "--test", "{can_test}"], "experimental.bus socketcan:nosuchcan7: this host has no"),
    (["run", "{can_test}", "--check"], "experimental.bus socketcan:nosuchcan7: this host has no"),
    (["run", "--lockstep", "--duration", "2", "--inject", "kill:numerical@5"], "the test lasts 2 s"),
    (["certs", "--check", "certs/numerical", "--valid-for", "-1"], "--valid-for -1"),
    (["schema", "tests"], "kind 'tests' is unknown"),
])
def test_user_mistakes_are_one_clear_line(argv, needle, capsys, tmp_path):
    can_test = tmp_path / "can.toml"
    can_test.write_text('[experimental]\nsetup = "can"\nbus = "socketcan:nosuchcan7"\n')
    argv = [a.replace("{can_test}", str(can_test)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.fixture
def short_record(tmp_path):
    """Three seconds of a 2.5 Hz pulse train, as a two-column CSV."""
    t = np.arange(0, 3, 0.005)
    a = 2.0 * np.sin(2 * np.pi * 2.5 * t) * np.exp(-((t - 1.2) ** 2) / 0.3)
    path = tmp_path / "pulse.csv"
    np.savetxt(path, np.column_stack([t, a]), delimiter=",", header="time_s,accel_m_per_s2", comments="")
    return path


def test_benchmark_json_schema(short_record, tmp_path, capsys):
    out = tmp_path / "b.json"
    rc = main(["benchmark", "vrths", "--controller", "pi-lead", "--record", str(short_record),
               "--scale", "1.0", "--cases", "1,4", "--perturbed", "2", "--json", str(out),
               "--plot", str(tmp_path / "b.png")])
    assert rc == 0
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr()
    table = printed.out
    # off a terminal, a status line names the case that finished (the first one at once, the last at the end)
    assert "rths benchmark vrths: 1/6 runs done, 5 remaining (17 %); case 1 run 1/3" in printed.err
    assert "rths benchmark vrths: 6/6 runs done, 0 remaining (100 %); case 4 run 3/3" in printed.err
    assert "J2_floor" in table and "nominal" in table
    res = json.loads(out.read_text())
    for key in ("controller", "record", "scale", "rate_hz", "wall_s", "sim_s", "cases"):
        assert key in res
    assert set(res["cases"]) == {"1", "4"}
    nom = res["cases"]["1"]["nominal"]
    for key in [f"J{i}" for i in range(1, 10)] + ["J2_floor", "peak_force_N", "void"]:
        assert key in nom
    assert nom["void"] is False and nom["J2"] > nom["J2_floor"] > 0
    pert = res["cases"]["4"]["perturbed"]
    assert pert["runs"] == 2 and pert["void"] == 0
    assert set(pert["J2"]) == {"mean", "max"} and pert["J2"]["max"] >= pert["J2"]["mean"]


def test_simulate_json(short_record, tmp_path):
    out = tmp_path / "s.json"
    assert main(["simulate", "--structure", "vrths:2", "--record", str(short_record), "--scale", "1",
                 "--integrator", "rk4", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["integrator"] == "rk4" and res["rate_hz"] == 4096
    assert len(res["peak_disp_m"]) == 3 and len(res["rms_disp_m"]) == 3
    # RK4 at 4096 Hz is far more accurate than anything the benchmark resolves
    assert max(res["nrms_error_vs_exact_pct"]) < 1e-3


def test_controller_options_reach_the_controller(short_record, tmp_path):
    out = tmp_path / "o.json"
    assert main(["benchmark", "vrths", "--controller", "pi-lead", "--option", "lead=false", "--record",
                 str(short_record), "--scale", "1", "--cases", "1", "--json", str(out), "--quiet"]) == 0
    no_lead = json.loads(out.read_text())
    assert no_lead["options"] == {"lead": False}
    assert main(["benchmark", "vrths", "--controller", "pi-lead", "--record", str(short_record),
                 "--scale", "1", "--cases", "1", "--json", str(out), "--quiet"]) == 0
    with_lead = json.loads(out.read_text())
    # the lead filter removes most of the PI loop's delay (Silva et al.: about 12 ms -> 5 ms)
    assert no_lead["cases"]["1"]["nominal"]["J1"] > with_lead["cases"]["1"]["nominal"]["J1"] + 3


@pytest.mark.parametrize("opt,needle", [("bogus=1", "its options are: kp, ki, lead"), ("noequals", "KEY=VALUE")])
def test_bad_controller_option_is_one_clear_line(short_record, opt, needle, capsys):
    assert main(["benchmark", "vrths", "--controller", "pi-lead", "--option", opt, "--record",
                 str(short_record), "--cases", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_progress_is_a_status_line_off_a_terminal(capsys, monkeypatch):
    from rths.cli.common import Progress

    clock = iter([0.0, 1.0, 6.0, 7.0])
    monkeypatch.setattr("time.monotonic", lambda: next(clock))
    bar = Progress("rths campaign c", 40, unit="run")
    for done in (1, 2, 3, 40):     # at once, then not before 5 s, then at 6 s, and the end always
        bar.update(done, "record elcentro")
    bar.close()
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["rths campaign c: 1/40 runs done, 39 remaining (2 %); record elcentro",
                     "rths campaign c: 3/40 runs done, 37 remaining (8 %); record elcentro",
                     "rths campaign c: 40/40 runs done, 0 remaining (100 %); record elcentro"]
    quiet = Progress("rths campaign c", 4, quiet=True)
    quiet.update(4)
    assert capsys.readouterr().err == ""
