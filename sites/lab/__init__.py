"""rths.sites.lab: where the actuators are.

``can_setup``       CanSetup: the experimental setup whose CiA 408 nodes sit behind the CAN wire
``safety``          the experimental site's interlocks: target checks, force margin, energy indicator
``faults``          fault injection for dry runs (``rths run --inject``)
``identification``  identify the transfer system through the site's own setup
``tracking``        predefined-trajectory tracking tests through a setup and a controller
"""
