"""The shake-table figures (rths.experiments.shake_table_plots) from a real short run: the bare
table identified (8 s) and driven by both controllers through 3 s of El Centro; each PNG read
back (its size is the figure's, and it is not blank)."""

from __future__ import annotations

import numpy as np
from matplotlib import image

from rths.experiments import shake_table as st
from rths.experiments.shake_table_plots import plot_benchmark
from rths.structures.ground_motion import GroundMotion, elcentro


def test_the_four_figures_of_a_short_bare_table_run(tmp_path):
    gm = elcentro()
    k0 = int(1.0 / gm.dt)
    record = GroundMotion(gm.dt, gm.accel[k0:k0 + int(3.0 / gm.dt)], "elcentro-3s").padded(0.5, 0.5)
    motion, _, _ = st.table_motion(record, 1 / 1024)
    res = st.run_specimen("bare", motion, identification_s=8.0)
    paths = plot_benchmark({"bare": res}, tmp_path / "st.png")        # the suffix is the stem's
    assert [p.name for p in paths] == ["st_accel.png", "st_spectra.png", "st_frf.png", "st_ident.png"]
    for p in paths:
        img = image.imread(str(p))
        assert img.shape[0] > 200 and img.shape[1] > 400, (p, img.shape)
        assert np.mean(img[..., :3] < 0.9) > 0.01, f"{p} is blank"
