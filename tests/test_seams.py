"""The seams: what the hybrid loop, the actor and the sites rely on is what the protocols declare,
and the implementations the loop meets satisfy them (runtime_checkable isinstance)."""

import math

from rths.controllers import make_controller
from rths.emulator.setup import benchmark_setup
from rths.seams import (
    NO_DEADLINE,
    ExperimentalSetup,
    ExperimentalSite,
    LabSite,
    NumericalSubstructure,
    StepController,
    SupervisedSite,
)
from rths.sites.lab.safety import SafetySupervisor
from rths.sites.loop.hybrid import TargetLimits
from rths.sites.loop.local import LocalSite
from rths.structures.substructure import PrescribedTrajectory

DT = 1 / 4096


def _local():
    return LocalSite(make_controller("pi-lead", DT), benchmark_setup(dt=DT, seed=0))


def test_the_implementations_satisfy_their_protocols():
    local = _local()
    assert isinstance(local.setup, ExperimentalSetup)
    assert isinstance(local.controller, StepController)
    assert isinstance(local, ExperimentalSite) and isinstance(local, LabSite)
    assert not isinstance(local, SupervisedSite)          # no interlocks of its own
    guarded = SafetySupervisor(local, TargetLimits(displacement=7e-3))
    assert isinstance(guarded, SupervisedSite) and guarded.local is local
    assert isinstance(PrescribedTrajectory([0.0, 1e-3], DT), NumericalSubstructure)


def test_a_lockstep_deadline_never_passes():
    assert NO_DEADLINE == math.inf


def test_a_lab_site_bridges_lost_ticks_through_its_controller():
    """``bridge`` steps the controller (its memory of the target moves) without executing a step."""
    local = _local()
    local.set_trial(0, 0.0, 0.0, 0.0)
    local.get_daq(0)
    before = local.command
    local.bridge([(1e-3, 0.0, 0.0), (2e-3, 0.0, 0.0)])
    assert local.command == before            # nothing was executed
    local.set_trial(1, 3e-3, 0.0, 0.0)
    local.get_daq(1)
    assert local.command != before
