"""A controller's options typed by its signature (rths.controllers.options): text from the
command line becomes the declared type, and the controller receives it."""

import pytest

from rths.controllers.base import design_controller
from rths.controllers.options import check_options
from rths.errors import UserError
from rths.identification.siso import IdentifiedModel


def test_text_takes_the_declared_type():
    got = check_options("model-based-fffb", {"adapt": "False", "order": "3", "adapt_rate": "2e-3", "band_hz": None})
    assert got == {"adapt": False, "order": 3, "adapt_rate": 2e-3, "band_hz": None}
    assert type(got["order"]) is int and type(got["adapt_rate"]) is float
    assert check_options("pi-lead", {"lead": "off", "kp": 2})["lead"] is False


def test_the_option_reaches_the_controller(benchmark_plant_tf):
    num, den = (list(c) for c in (benchmark_plant_tf.num[0][0], benchmark_plant_tf.den[0][0]))
    model = IdentifiedModel(num=num, den=den, delay_s=0.0, specimen={"m": 29.13, "c": 114.2, "k": 1.19e6},
                            band_hz=(0.1, 100.0), noise_rms={"x": 0.0, "f": 0.0}, dt=1 / 4096, meta={})
    on = design_controller("model-based-fffb", 1 / 4096, model=model, options={})
    off = design_controller("model-based-fffb", 1 / 4096, model=model,
                            options=check_options("model-based-fffb", {"adapt": "False"}))
    assert on.adaptation is not None and off.adaptation is None   # the string "False" would have left it on


@pytest.mark.parametrize("options, text, needle", [
    ({"adpt": True}, True, "did you mean 'adapt'?"),
    ({"adapt": "maybe"}, True, "not a boolean"),
    ({"order": "3.5"}, True, "not a whole number"),
    ({"order": "nan"}, True, "not a number"),
    ({"adapt_rate": True}, True, "not a finite number"),
    ({"adapt": "false"}, False, "is text; write a boolean"),    # a TOML table: quoted values are mistakes
    ({"order": "3"}, False, "is text; write a number"),
])
def test_mistakes_name_the_option_and_the_fix(options, text, needle):
    with pytest.raises(UserError, match=needle.replace("?", r"\?")):
        check_options("model-based-fffb", options, text=text)
