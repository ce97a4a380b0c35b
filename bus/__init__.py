"""rths.bus: the wire.

Its modules::

    ``can``                   CAN bus URLs opened through python-can, the bus recorder and replay
    ``canopen_proto``         CANopen CiA 301/408 framing, the SDO server, the object dictionary typed by
                              the shipped EDS (``data/``), the struct PDO codecs of the actuator
    ``canopen_master``        the experimental site's CANopen master of the actuator nodes
    ``current_driver_proto``  the wire of an MR damper's current driver node (objects, PDO codecs)
    ``current_driver``        the master's side of that driver
    ``zenoh``                 zenoh sessions (loopback, scouting off), key expressions, inboxes, liveliness
    ``zenoh_log``             zenoh's own log in the site's log: refused peers, denied messages, counted
    ``messages``              the sites' versioned binary messages over zenoh
    ``sequence``              sequence-number checks of a stream
    ``security``              a test's certificates and access rules (mutual TLS)
    ``link_model``            a statistical model of one direction of a network link (delay, loss, stalls)
"""

from .can import BusRecorder, CanBus, open_bus, parse_bus_url, replay, socketcan_available

__all__ = ["BusRecorder", "CanBus", "open_bus", "parse_bus_url", "replay", "socketcan_available"]
