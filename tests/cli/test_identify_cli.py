"""``rths identify`` end to end on the emulated benchmark setup."""

import json
import subprocess
import sys

import control as ct
import numpy as np

from rths.cli import main
from rths.identification.siso import IdentifiedModel


def true_frf(f):
    """Benchmark plant of Silva et al. 2020 (python-control)."""
    a1b0, a2, a3, b1, b2, me, ke, gain = 2.1283e13, 4.2297e6, 3.3, 425.0, 9.9976e4, 29.13, 1.19e6, 1.0261
    s = ct.tf("s")
    zs = me * s**2 + 2 * 0.0097 * np.sqrt(me * ke) * s + ke
    den = (s**2 + b1 * s + b2) * ((s + a3) * zs + a2 * s)
    g = gain * a1b0 / (den + a1b0)
    return np.array([complex(g(2j * np.pi * fi)) for fi in f])


def test_identify_writes_model_and_plot(tmp_path, capsys):
    out, png = tmp_path / "model.json", tmp_path / "fit.png"
    rc = main(["identify", "--seed", "4", "--signal", "blwn",
               "--amplitude", "0.4e-3", "--band", "0.1,100", "--duration", "16", "--orders", "0,5",
               "--out", str(out), "--plot", str(png), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "equivalent delay" in text
    model = IdentifiedModel.load(out)
    f = np.linspace(0.5, 30, 60)
    ratio = model.frequency_response(f) / true_frf(f)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 1.0
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 5.0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(out.read_text())["meta"]["signal"] == "blwn"


def test_identify_bad_input_is_one_line_exit_2(tmp_path):
    cmd = [sys.executable, "-m", "rths", "identify", "--band", "100,1", "--out", str(tmp_path / "m.json")]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "--band" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run(cmd[:4] + ["--orders", "x", "--out", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--orders" in res.stderr


def test_identify_through_the_can_wire_matches_the_plant(tmp_path, capsys, bus_url):
    """--bus: the excitation runs through the CAN nodes (an emulator started behind a bus), the
    model describes the plant behind the wire."""
    out = tmp_path / "wire.json"
    rc = main(["identify", "--bus", bus_url("virtual"), "--seed", "4", "--duration", "16", "--rate", "2048",
               "--json", str(out), "--quiet"])
    assert rc == 0
    model = IdentifiedModel.load(out)
    assert model.meta["setup"].startswith("virtual:")
    f = np.linspace(0.5, 30, 60)
    ratio = model.frequency_response(f) / true_frf(f)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 1.0
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 3.0


def test_output_paths_are_checked_before_the_work(tmp_path, capsys):
    t0 = __import__("time").monotonic()
    assert main(["identify", "--json", str(tmp_path / "no" / "m.json")]) == 2
    assert main(["identify", "--json", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "is a directory" in err
    assert __import__("time").monotonic() - t0 < 5.0   # refused before 40 s of excitation
