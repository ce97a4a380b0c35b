"""Shared test fixtures (tests have no ``__init__.py``; pytest finds this file by name)."""

import os
import random
import uuid
from pathlib import Path

import pytest

from rths.bus.can import socketcan_available

#: the shared records (the benchmark's ground motions): $RTHS_SHARED_DATA, else ``../shared/data``
#: beside the checkout, where CI lays them out; never copied into the repository
SHARED_DATA = Path(os.environ.get("RTHS_SHARED_DATA") or Path(__file__).resolve().parents[2] / "shared" / "data")

VCAN_SKIP = "no SocketCAN vcan0 on this kernel; the vcan suite runs under qemu (.ci/vcan-qemu.sh)"


def _bus_url(kind: str, prefix: str = "test") -> str:
    """A fresh bus URL of one transport.

    ``virtual``: a bus name of its own (``virtual:<prefix>-<8 hex>``); ``udp``: a random
    interface-local group and port (``udp:ff11::<hex>@<40000-59999>``, CONTRIBUTING's network
    rule); ``vcan``: ``socketcan:vcan0``, or the test is skipped where the kernel has none.
    """
    if kind == "virtual":
        return f"virtual:{prefix}-{uuid.uuid4().hex[:8]}"
    if kind == "udp":
        return f"udp:ff11::{random.randrange(1, 0xFFFF):x}@{random.randrange(40000, 60000)}"
    if not socketcan_available("vcan0"):
        pytest.skip(VCAN_SKIP)
    return "socketcan:vcan0"


@pytest.fixture
def bus_url():
    """Factory ``bus_url(kind, prefix="test")``: a fresh URL per call (see :func:`_bus_url`)."""
    return _bus_url


@pytest.fixture(scope="session")
def benchmark_plant_tf():
    """x/u of the benchmark plant built with python-control from its block diagram (Silva et al.
    2020: servo-valve, actuator with its natural velocity feedback, specimen, gain), independently
    of rths's own state-space realisation."""
    import control

    from rths.emulator.transfer_system import BENCHMARK_PARAMS as P

    s = control.tf("s")
    gv = P.a1b0 / (s**2 + P.b1 * s + P.b2)
    ga = 1 / (s + P.a3)
    gs = 1 / (P.me * s**2 + P.ce * s + P.ke)
    loop = gv * ga * gs
    return control.minreal(P.gain * loop / (1 + loop + P.a2 * s * ga * gs), verbose=False)


@pytest.fixture
def rths_user_error():
    """Run ``rths ARGS`` as its own process and check a user mistake's answer: exit status 2,
    one line on stderr, no traceback.  Returns that line."""
    import subprocess
    import sys

    def run(*args: str) -> str:
        done = subprocess.run([sys.executable, "-m", "rths", *args], capture_output=True, text=True,
                              timeout=60, check=False)
        err = done.stderr.strip()
        assert done.returncode == 2, done
        assert "Traceback" not in err and len(err.splitlines()) == 1, err
        return err

    return run


def shared_record(*parts: str) -> Path:
    """The shared record ``SHARED_DATA/parts...``; the calling test is skipped, naming the path
    it looked for, where it is absent (a user's clone without ``../shared``)."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared record {path} is absent (set RTHS_SHARED_DATA to the folder holding vrths-benchmark/, "
                    "or put shared/data beside the checkout)")
    return path


@pytest.fixture(scope="session")
def shared_data():
    """Factory ``shared_data("vrths-benchmark", "elcentro.csv") -> Path`` (:func:`shared_record`)."""
    return shared_record
