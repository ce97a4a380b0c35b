"""Every bad input answered before work starts: one line naming the flag or field and the fix,
exit status 2, no traceback, and nothing written or started.

The sweep covers every command and the classes of mistake a new user makes (issue 25): what was
a traceback, what was reported only after the work, what was accepted silently, and what was
answered vaguely; misspellings get the nearest name.  Each case runs the real command line in
this process (``rths.cli.main``) against files made here.
"""

from pathlib import Path

import pytest

from rths.cli import main

CAN = '[experimental]\nsetup = "can"\nbus = "socketcan:nosuchcan7"\n'
FILES = {
    "can.toml": CAN,
    "number.toml": "test = 5\n",
    "empty.toml": "",
    "lockstep_policy.toml": '[test]\nmode = "lockstep"\n[link]\npolicy = "predicted"\n',
    "emulated_bus.toml": '[experimental]\nsetup = "emulated"\nbus = "socketcan:can0"\n',
    "case_true.toml": "[structure]\ncase = true\n",
    "adapt_text.toml": '[controller]\nname = "model-based-fffb"\noptions = {adapt = "False"}\n',
    "short_identification.toml": '[test]\nmode = "lockstep"\n[identification]\nduration_s = 2\n',
    "a_file": "not a folder\n",
    "no_header.csv": "".join(f"{0.01 * i:.2f},{0.1 * (i % 7):.1f}\n" for i in range(300)),
}

# (command line with {tmp} for the folder of FILES, what the one line must say)
CASES = {
    # tracebacks before
    "kernel without CAN (emulator)": (["emulator", "--bus", "socketcan:nosuchcan7"], "no SocketCAN interface nosuchcan7"),
    "kernel without CAN (site)": (["site", "emulator", "--test", "{tmp}/can.toml"], "experimental.bus socketcan:nosuchcan7"),
    "kernel without CAN (run)": (["run", "{tmp}/can.toml", "--check"], "experimental.bus socketcan:nosuchcan7"),
    "duration inf": (["run", "--duration", "inf"], "--duration must be finite"),
    "runs dir is a file": (["run", "--lockstep", "--runs-dir", "{tmp}/a_file"], "--runs-dir {tmp}/a_file: is a file"),
    "certs out is a file": (["certs", "--test", "t", "--out", "{tmp}/a_file"], "--out {tmp}/a_file: is a file"),
    "section is a number": (["run", "{tmp}/number.toml", "--check"], "test: Input should be a valid dictionary"),
    # errors that came after the work
    "json folder missing (run)": (["run", "--json", "/nonexistent/s.json"], "/nonexistent does not exist"),
    "json folder missing (simulate)": (["simulate", "--json", "/nonexistent/s.json"], "/nonexistent does not exist"),
    "json folder missing (identify)": (["identify", "--json", "/nonexistent/m.json"], "/nonexistent does not exist"),
    "json folder missing (track)": (["track", "--json", "/nonexistent/t.json"], "/nonexistent does not exist"),
    "json folder missing (benchmark)": (["benchmark", "vrths", "--json", "/nonexistent/b.json"], "/nonexistent does not exist"),
    "table folder missing (campaign)": (["campaign", "examples/campaign_fffb_study.toml", "--table", "/nonexistent/t.md"],
                                        "/nonexistent does not exist"),
    "wan profile at --check": (["run", "--wan-profile", "/nonexistent.toml", "--check"], "--wan-profile /nonexistent.toml"),
    "live port": (["run", "--live", "--live-port", "70000"], "--live-port must be 0 (any free port) to 65535"),
    "live port taken": (["run", "--live", "--live-port", "{taken}", "--check"], "--live-port {taken}: cannot listen"),
    "multi-actuator bus": (["benchmark", "multi-actuator", "--can", "socketcan:nosuchcan7"], "--can socketcan:nosuchcan7"),
    "multi-actuator output": (["benchmark", "multi-actuator", "--json", "/nonexistent/m.json"], "/nonexistent does not exist"),
    "controller option at --check": (["run", "{tmp}/adapt_text.toml", "--check"],
                                     "controller.options adapt=False: 'False' is text; write a boolean"),
    "identification too short": (["run", "{tmp}/short_identification.toml", "--check"],
                                 "identification.duration_s = 2 s gives 2 one-second Welch segments"),
    "inject after the end": (["run", "--lockstep", "--duration", "2", "--inject", "kill:numerical@5"], "the test lasts 2 s"),
    # accepted silently
    "option typed as its parameter": (["benchmark", "vrths", "--controller", "model-based-fffb", "--option", "adapt=maybe"],
                                      "'maybe' is not a boolean"),
    "lockstep with a long-link policy": (["run", "{tmp}/lockstep_policy.toml", "--check"], "link.policy"),
    "empty test definition": (["run", "{tmp}/empty.toml", "--check"], "an empty test definition"),
    "bus with the emulated setup": (["run", "{tmp}/emulated_bus.toml", "--check"], "experimental.bus"),
    "case = true": (["run", "{tmp}/case_true.toml", "--check"], "structure.case"),
    "negative valid-for": (["certs", "--check", "{tmp}", "--valid-for", "-1"], "--valid-for -1"),
    "negative start timeout": (["site", "numerical", "--test", "{tmp}/can.toml", "--start-timeout", "-1"],
                               "--start-timeout must be positive"),
    # vague
    "missing emulator config": (["emulator", "--config", "{tmp}/nope.toml"], "--config {tmp}/nope.toml: no such file"),
    "replay of a folder": (["replay", "{tmp}"], "is a folder"),
    "truncated recording": (["analyze", "{tmp}/cut", "--no-plots"], "the recordings are cut short: numerical.mcap"),
    "scheduler address": (["campaign", "examples/campaign_fffb_study.toml", "--scheduler", "tcp:/x"],
                          "give a scheduler address like tcp://HOST:8786"),
    "scheduler nobody runs": (["campaign", "examples/campaign_fffb_study.toml", "--scheduler", "tcp://127.0.0.1:9"],
                              "no Dask scheduler answered"),
    "record without units": (["simulate", "--record", "{tmp}/no_header.csv"], "give --units g, m/s2 or cm/s2"),
    # misspelled: the nearest name
    "command": (["rnu"], "did you mean 'run'?"),
    "flag": (["run", "--durtion", "5"], "did you mean '--duration'?"),
    "sub-command flag": (["benchmark", "vrths", "--controler", "pi-lead"], "did you mean '--controller'?"),
    "controller": (["controllers", "model-based-fffbb"], "did you mean 'model-based-fffb'?"),
    "controller in a definition": (["run", "--controller", "pi-led", "--check"], "did you mean 'pi-lead'?"),
    "controller option": (["benchmark", "vrths", "--controller", "model-based-fffb", "--option", "adpt=1"],
                          "did you mean 'adapt'?"),
    "scenario": (["run", "--inject", "kil:numerical@2"], "did you mean 'kill:numerical'?"),
    "site role": (["site", "experimentl", "--test", "x.toml"], "did you mean 'experimental'?"),
    "schema kind": (["schema", "tests"], "did you mean 'test'?"),
}


@pytest.fixture
def folder(tmp_path):
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "cut").mkdir()   # a site's recording cut off after its first record (a killed writer)
    (tmp_path / "cut" / "numerical.mcap").write_bytes(b"\x89MCAP0\r\n\x01" + (20).to_bytes(8, "little") + b"abc")
    return tmp_path


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_input_is_one_line_before_any_work(case, folder, capsys, monkeypatch):
    import socket

    argv, needle = CASES[case]
    taken = socket.socket()   # a port someone already listens on
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    port = str(taken.getsockname()[1])
    argv, needle = [a.replace("{taken}", port) for a in argv], needle.replace("{taken}", port)
    monkeypatch.chdir(Path(__file__).resolve().parents[2])   # examples/ as a user has it
    before = sorted(p.name for p in folder.iterdir())
    code = main([a.replace("{tmp}", str(folder)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert needle.replace("{tmp}", str(folder)) in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in folder.iterdir()) == before        # nothing written
    taken.close()
