"""rths.sites: the processes a user launches and the hybrid loop that drives them, split by job.

Its modules::

    ``loop``         the one hybrid loop and what runs inside it: the experimental-site seam, clocks,
                     the local site, multi-rate, simulated links, the batched loop, time-scale policies
    ``lab``          where the actuators are: the CAN setup, interlocks, fault injection,
                     identification and tracking tests through the lab's own setup
    ``recording``    what a site keeps and shows: MCAP recorders, replay, the live view, ``rths analyze``
    ``distributed``  the sites as processes over zenoh: numerical, experimental, the coordinator, the
                     actor and shadow pair, the link check, the emulated WAN, the Smith predictor
"""
