"""rths.sites.loop: the one hybrid loop, its clocks and the sites that sit behind its seam
(the seam itself, the ExperimentalSite and ExperimentalSetup protocols, is :mod:`rths.seams`).

Its modules::

    ``hybrid``      ``run_hybrid(numerical, site, clock)``: the one loop; Lockstep and Periodic clocks;
                    HybridResult, the one record of every loop (``to_dict()`` for JSON)
    ``local``       LocalSite: a controller and a setup in this process
    ``composite``   CompositeSite: several experimental sites behind the one seam (several labs, one loop)
    ``multirate``   the numerical step spanning several actuator periods (predictor-corrector between)
    ``link_sim``    the link policies (realtime, predicted, continuous) as sites over a modelled link,
                    driven by ``run_hybrid`` in process
    ``timescale``   the numerics of the time-scale policies: jitter buffer, continuous time, Smith predictor
    ``batch``       the hybrid loop for many independent runs at once (a batch axis on every state)
"""
