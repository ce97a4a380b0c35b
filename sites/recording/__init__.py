"""rths.sites.recording: what a site keeps, shows and reads back.

``recorder``  every stream a site sees, written to its own MCAP file without stalling the loop
``live``      the live view: a run's streams served to the Foxglove app
``replay``    a recording republished on zenoh at its recorded pace
``analyze``   ``rths analyze``: the criteria and plots of a run, from its files
"""
