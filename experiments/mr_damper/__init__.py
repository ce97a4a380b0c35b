"""rths.experiments.mr_damper: the seed's MR damper experiments (force tracking, semi-active RTHS, CSI).

Phillips & Spencer (NSEL report 028, 2011) test a large-scale MR damper as the experimental
substructure of real-time hybrid simulations (ch. 4 and §6.7; the benchmark study of Phillips et
al. 2010).  Here the lab is emulated: a 252 kN servo-hydraulic actuator pushes a 200 kN-class MR
damper (:class:`~rths.emulator.damper_transfer_system.MRDamperTransferSystem`, in the setup
:func:`~rths.emulator.damper_transfer_system.damper_setup`), whose current driver is the
experimental site's second device.

Its modules::

    ``model``       the building and the semi-active law that rides with its trials (the numerical side)
    ``lab``         the experimental sites, the CAN setup, the actuator's identification and controller,
                    and the plug-in serving the test to the distributed sites (:data:`lab.SITES`)
    ``runs``        the experiments: the building RTHS, the ideal-actuator reference, force tracking, CSI
    ``studies``     the benchmark (``rths benchmark mr-damper``), the LQR weight sweep, the oil column
    ``definition``  the test definition run in one process (``examples/mr_damper_building.toml``)
    ``plots``       the figures

The command line is :mod:`rths.cli.mr_damper`.  The names below are re-exported for scripts.
"""

from rths.emulator.damper_transfer_system import DAMPER_LIMITS, NOISE_RMS_F, NOISE_RMS_X, damper_setup

from .definition import run_definition
from .lab import (
    LAB_FORCE_N,
    LAB_STROKE_M,
    LAB_VELOCITY_MPS,
    IdealDamperSite,
    MRDamperSite,
    damper_host_config,
    design_actuator_controller,
    driver_of,
    identify_damper_actuator,
    identify_damper_actuator_test,
    lab_host_config,
    lab_setup,
    numerical_model,
    open_damper_can_setup,
    strategy_of,
)
from .model import RATE_HZ, STRATEGIES, AuxiliarySubstructure, SemiActiveCommand, SemiActiveResult, building, make_law
from .runs import (
    CSI_CURRENTS,
    FORCE_LAWS,
    force_tracking_trajectory,
    load_record_by_name,
    run_building,
    run_csi,
    run_force_tracking,
    run_numerical_reference,
    run_semiactive_hybrid,
    run_uncontrolled,
    shaping_diagnostics,
)
from .studies import (
    SHAPING_PAIR,
    benchmark_goals,
    format_table,
    ideal_normalised_peak_drift,
    normalised_peak_drift,
    oil_column_study,
    record_entry,
    run_mr_damper_benchmark,
    weight_sweep,
)

__all__ = [
    "RATE_HZ", "STRATEGIES", "building", "damper_setup", "MRDamperSite", "IdealDamperSite", "SemiActiveResult",
    "SemiActiveCommand", "AuxiliarySubstructure", "run_semiactive_hybrid", "run_building", "run_uncontrolled",
    "identify_damper_actuator", "design_actuator_controller", "make_law", "run_force_tracking", "run_csi",
    "run_mr_damper_benchmark", "load_record_by_name", "run_definition", "DAMPER_LIMITS", "NOISE_RMS_X", "NOISE_RMS_F",
    "run_numerical_reference", "force_tracking_trajectory", "FORCE_LAWS", "CSI_CURRENTS",
    "identify_damper_actuator_test", "normalised_peak_drift", "format_table", "damper_host_config",
    "open_damper_can_setup", "shaping_diagnostics", "weight_sweep", "numerical_model", "lab_setup", "lab_host_config",
    "driver_of", "strategy_of", "oil_column_study", "ideal_normalised_peak_drift", "SHAPING_PAIR", "record_entry",
    "benchmark_goals", "LAB_STROKE_M", "LAB_VELOCITY_MPS", "LAB_FORCE_N",
]
