"""``rths analyze`` on a recorded pure-delay tracker: the criteria it prints and writes are the
closed forms (J1 = d dt; J2 = J3 = 200 sin(pi f d dt) % for a sinusoid, Silva et al. 2020), the
figures land where asked, and a wrong path is a one-line error with exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rths.cli import main
from rths.sites.recording.recorder import Recorder

DT, F, D = 1 / 1024, 2.0, 5


@pytest.fixture
def record(tmp_path):
    n = 1024 * 4
    k = np.arange(n)
    xd = 1e-3 * np.sin(2 * np.pi * F * DT * k)
    xm = 1e-3 * np.sin(2 * np.pi * F * DT * (k - D))
    path = tmp_path / "exp.mcap"
    with Recorder(path, "exp", dt=DT) as rec:
        for i in range(n):
            rec.log_trial(i, i * DT, xd[i])
            if i + 1 < n:
                rec.log_daq(i, (i + 1) * DT, xm[i + 1], 0.0)
    return path


def test_analyze_prints_and_writes_the_closed_form_criteria(record, tmp_path, capsys):
    out = tmp_path / "crit.json"
    assert main(["analyze", str(record), "--json", str(out), "--plots", str(tmp_path / "figs")]) == 0
    res = json.loads(out.read_text())
    crit = res["criteria"]
    tau = D * DT
    assert crit["J1"] == pytest.approx(tau * 1e3)
    assert crit["J2"] == pytest.approx(200 * np.sin(np.pi * F * tau), rel=2e-3)
    assert crit["J3"] == pytest.approx(200 * np.sin(np.pi * F * tau), rel=2e-3)
    assert {p.name for p in (tmp_path / "figs").glob("*.png")} >= {"tracking.png", "error.png"}
    printed = capsys.readouterr().out
    assert "J1 4.883" in printed and f"wrote {out}" in printed


def test_analyze_without_plots_and_a_wrong_path(record, tmp_path, capsys):
    assert main(["analyze", str(record), "--no-plots"]) == 0
    assert not list(tmp_path.glob("*.png"))
    assert main(["analyze", str(tmp_path / "nope.mcap")]) == 2
    assert "nope.mcap: no such run directory or recording" in capsys.readouterr().err
