"""Test definitions with several experimental sites: named labs, their views, their checks."""

import tomllib

import pytest

from rths.cli import main
from rths.config.definition import apply_overrides, digest, dump_toml, load_test, parse_test
from rths.config.multisite import interface_columns, lab_of, lab_view, site_ids
from rths.errors import UserError

TWO = """
[test]
name = "two"
mode = "lockstep"

[controller]
name = "pi-lead"

[experimental.A]
interface = [1]
setup = "can"
bus = "udp:"

[experimental.B]
interface = [2]
setup = "emulated"
seed = 3
stroke_m = 0.006

[experimental.B.controller]
name = "model-based-fffb"

[sites.experimental.B]
listen = ["tcp/127.0.0.1:7449"]
"""


def _parse(text):
    return parse_test(tomllib.loads(text), "two.toml")


def test_named_labs_and_what_each_lab_runs():
    defn = _parse(TWO)
    assert list(defn.labs) == ["A", "B"] and site_ids(defn) == ["experimental.A", "experimental.B"]
    assert interface_columns(defn) == {"A": [0], "B": [1]} and lab_of(defn, "experimental.B") == "B"
    b = lab_view(defn, "B")   # a one-site definition: the lab's code is today's
    assert not b.labs and b.experimental.setup == "emulated" and b.experimental.seed == 3
    assert b.experimental.stroke_m == 0.006 and b.controller.name == "model-based-fffb"
    assert b.sites.experimental.listen == ["tcp/127.0.0.1:7449"]
    a = lab_view(defn, "A")
    assert a.controller.name == "pi-lead" and a.experimental.bus == "udp:"
    with pytest.raises(UserError, match="labs are: A, B"):
        lab_view(defn, "C")
    with pytest.raises(UserError, match="name one"):
        lab_view(defn, None)


def test_the_resolved_definition_reads_back_the_same():
    defn = _parse(TWO)
    text = dump_toml(defn)
    assert "[experimental.A]" in text and "[experimental.B]" in text and "labs" not in text
    again = _parse(text)
    assert digest(again) == digest(defn) and again.labs["B"].controller.name == "model-based-fffb"
    moved = apply_overrides(defn, **{"labs.A.bus": "udp:ff11::1234@45000"})
    assert moved.labs["A"].bus == "udp:ff11::1234@45000" and moved.labs["B"].bus == "udp:"


def test_one_experimental_site_keeps_its_form_and_meaning():
    defn = load_test("examples/vrths_case1.toml")
    assert not defn.labs and site_ids(defn) == ["experimental"] and lab_view(defn, None) is defn
    text = dump_toml(defn)
    assert "[experimental]" in text and "labs" not in text
    assert digest(_parse(text)) == digest(defn)
    driver = _parse('[structure]\nkind = "mr-damper-building"\n[experimental]\nspecimen = {kind = "mr_damper"}\n'
                    '[experimental.driver]\nnode_id = 3\n')
    assert not driver.labs and driver.experimental.driver.node_id == 3


@pytest.mark.parametrize("text,needle", [
    ('[experimental.A]\ninterface = [1]\n[experimental.B]\ninterface = [1]\n', "experimental.B.interface: floor 1 is lab A's"),
    ('[experimental]\nsetup = "can"\n[experimental.A]\ninterface = [1]\n', "either one site's fields"),
    ('[experimental.A]\ninterface = [4]\n', "experimental.A.interface: give the benchmark frame's floors"),
    ('[experimental.A]\ninterface = [1, 2]\n', "one actuator per lab"),
    ('[experimental.A]\ninterface = [1]\nstroke = 3\n', "experimental.A.stroke: unknown field"),
    ('[experimental.A]\nsetup = "x"\ninterface = [1]\n', "experimental.A.setup"),
    ('[experimental.A]\nsetup = "can"\n', "experimental.A.interface"),
    ('[experimental.A]\ninterface = [1]\nactuator_rate_hz = 1000\n', "experimental.A.actuator_rate_hz"),
    ('[experimental.A]\ninterface = [1]\n[sites.experimental.C]\nlisten = []\n', "sites.experimental.C: no lab"),
    ('[experimental.A]\ninterface = [1]\n[structure]\nkind = "mr-damper-building"\n', "MR damper test has one lab"),
    ('[experimental._A]\ninterface = [1]\n', "experimental._A: a lab's name"),
])
def test_a_wrong_multisite_field_is_named(text, needle):
    with pytest.raises(UserError) as err:
        _parse(text)
    assert needle in str(err.value)


def test_check_validates_every_sites_section(tmp_path, capsys):
    path = tmp_path / "two.toml"
    path.write_text(TWO)
    assert main(["run", str(path), "--check"]) == 0
    out = capsys.readouterr().out
    assert "[experimental.B]" in out
    path.write_text(TWO.replace("stroke_m = 0.006", "stroke_m = 0.02"))
    assert main(["run", str(path), "--check"]) == 2
    err = capsys.readouterr().err
    assert "experimental.B: experimental.stroke_m = 0.02 m exceeds this lab's" in err and "Traceback" not in err
