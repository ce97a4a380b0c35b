"""Two real zenoh peers on 127.0.0.1, the numerical site's and a lab stand-in's."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from rths.bus.zenoh import LivelinessWatch, free_port, key, open_session


@pytest.fixture
def two_peers():
    """Factory ``two_peers(test_id)``: ``num``, ``lab`` sessions, the lab's liveliness ``token``
    (as ``experimental``) and the numerical side's ``watch`` that has seen it; closed after the test."""
    opened, tokens = [], []   # a token no one holds is undeclared when collected: keep them

    def make(test_id: str) -> SimpleNamespace:
        ep = f"tcp/127.0.0.1:{free_port()}"
        num = open_session([ep])
        lab = open_session([f"tcp/127.0.0.1:{free_port()}"], [ep])
        opened.extend([lab, num])
        token = lab.liveliness().declare_token(key(test_id, "experimental", "alive"))
        tokens.append(token)
        watch = LivelinessWatch(num, test_id)
        assert watch.wait_for(["experimental"], 5.0)
        return SimpleNamespace(num=num, lab=lab, token=token, watch=watch)

    yield make
    for session in opened:
        session.close()
