"""The MR damper test definition (rths.experiments.mr_damper.definition): run short, in process,
it shows Dyke et al. (1996)'s passive result (the damper at its rated current at least halves
the first-storey drift of the passive-off case); its mistakes are named."""

from __future__ import annotations

import pytest

from rths.errors import UserError
from rths.experiments.mr_damper.definition import DEFINITION_FIELDS, run_definition


def _short(law: str) -> dict:
    return {"test": {"name": "short", "duration_s": 3.0}, "identification": {"duration_s": 2.0},
            "semiactive": {"law": law}, "experimental": {"noise": False}}


def test_passive_on_cuts_the_first_storey_drift_of_passive_off():
    off, on = run_definition(_short("passive-off")), run_definition(_short("passive-on"))
    assert (off["strategy"], on["strategy"], on["test"], on["setup"]) == ("passive_off", "passive_on", "short", "emulated")
    assert off["metrics"]["mean_current_A"] == 0.0
    assert on["metrics"]["mean_current_A"] == pytest.approx(2.5, rel=0.05)   # the driver's rating
    assert not on["metrics"]["void"] and not off["metrics"]["void"]
    assert on["metrics"]["peak_drift_m"][0] < 0.5 * off["metrics"]["peak_drift_m"][0]   # 0.25 here
    assert on["metrics"]["peak_damper_force_N"] > 3 * off["metrics"]["peak_damper_force_N"]


@pytest.mark.parametrize("definition, words", [
    ({"tset": {}}, "unknown sections ['tset']"),
    ({"test": {"rate": 1024}}, "[test] ['rate']: unknown field(s)"),
    ({"test": {"mode": "realtime"}}, "[test] mode"),
    ({"structure": {"kind": "frame"}}, "[structure] kind 'frame'"),
    ({"experimental": {"setup": "wires"}}, "[experimental] setup 'wires'"),
    ({"experimental": {"specimen": {"kind": "spring"}}}, "[experimental] specimen"),
    ({"semiactive": {"law": "skyhook"}}, "[semiactive] law 'skyhook': choose one of"),
    ({"semiactive": {"law": "passive-on", "command_shaping": True}}, "command_shaping applies to"),
    ({"experimental": {"driver": {"tau": 0.01}}}, "[experimental.driver] fields are"),
    ({"structure": "rk4"}, "[structure] must be a table"),
])
def test_mistakes_are_named_before_anything_runs(definition, words):
    with pytest.raises(UserError) as exc:
        run_definition(definition)
    assert words in str(exc.value)
    assert set(DEFINITION_FIELDS) >= {"test", "semiactive"}
