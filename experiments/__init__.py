"""rths.experiments: the benchmark and the seed's experiments, each as a plug-in of the test definitions.

Its modules::

    ``vrths``                the virtual RTHS benchmark (Silva et al. 2020) run in process, in lockstep
    ``vrths_batch``          the benchmark for many runs in one batched loop
    ``campaign``             campaigns: many benchmark runs from one file, in batches, on Dask
    ``mr_damper``            MR damper with semi-active control: force tracking, RTHS, CSI (a package:
                             model, lab, runs, studies, definition, plots)
    ``multi_actuator``       MIMO against decentralised model-based control on a three-storey frame
    ``shake_table``          shake-table acceleration tracking, baseline against model-based
    ``*_plots``              each experiment's figures

The seed's experiments as runnable test definitions: MR damper with semi-active control,
multi-actuator control, shake-table acceleration tracking (one module each).

``rths run FILE.toml`` recognises a definition of one of them (:func:`experiment_kind`) and runs it
with :func:`run_experiment`: in one process, in lockstep, with the emulated lab in process, or
for the MR damper also behind CAN (``[experimental] setup = "can"``: the actuator's node and the
damper's current-driver node in an ``rths emulator`` process).  The MR damper test also runs
through the distributed sites (``[test] sites = "distributed"``, ``examples/mr_damper_sites.toml``):
the building and its semi-active law in the numerical site's process, the damper's current
set-point carried over zenoh with every trial to the lab.  Each has its benchmark command too
(``rths benchmark mr-damper | shake-table | multi-actuator``).
"""

from __future__ import annotations

from pathlib import Path

from rths.config.loader import read_toml_file

__all__ = ["experiment_kind", "run_experiment", "EXPERIMENTS"]

EXPERIMENTS = ("mr-damper", "shake-table", "multi-actuator")


def experiment_kind(data: dict) -> str | None:
    """Which experiment a parsed test definition describes, or None (an RTHS of ``rths run``'s
    distributed sites, which an experiment asks for with ``[test] sites = "distributed"``)."""
    def table(value) -> dict:   # a section that is not a table: load_test names it
        return value if isinstance(value, dict) else {}

    if table(data.get("test")).get("sites") == "distributed":
        return None
    structure = table(data.get("structure"))
    specimen = table(data.get("experimental")).get("specimen") or {}
    if structure.get("kind") == "mr-damper-building":
        return "mr-damper"
    if isinstance(specimen, dict) and specimen.get("kind") == "shake_table":
        return "shake-table"
    if structure.get("kind") == "multi-actuator-frame":
        return "multi-actuator"
    return None


def run_experiment(path: str | Path, kind: str, run_dir: Path) -> dict:
    """Run the experiment ``kind`` that ``path`` defines; plots go into ``run_dir``."""
    path = Path(path)
    if kind == "mr-damper":
        from rths.experiments.mr_damper import run_definition

        return run_definition(path)
    if kind == "shake-table":
        from rths.experiments.shake_table import run_definition

        return run_definition(path, plot=str(run_dir / "shake_table"))
    from rths.experiments.multi_actuator import from_definition, run_multi_actuator_benchmark

    records: dict = {}
    result = run_multi_actuator_benchmark(from_definition(read_toml_file(path, "test definition")), records=records)
    try:
        from rths.experiments.multi_actuator_plots import save_all

        save_all(str(run_dir / "multi_actuator"), records, result)
    except Exception:  # noqa: BLE001 - the numbers are the result; the plots are a convenience
        pass
    return result
