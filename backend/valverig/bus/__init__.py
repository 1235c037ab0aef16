"""The rig's CAN protocol (``rig.dbc``, cantools), bus access (python-can) and the simulated
rig node. The worker and the simulated node both encode and decode through :mod:`codec`.

    BusError (RuntimeError)
     ├── ProtocolError        a frame that does not decode, or a protocol version we do not know
     └── BusConfigError       an interface that cannot be opened (missing driver, bad channel)
"""

from .codec import DBC_PATH, DBC_VERSION, PROTOCOL_MAJOR, BusError, ProtocolError

__all__ = ["DBC_PATH", "DBC_VERSION", "PROTOCOL_MAJOR", "BusError", "ProtocolError"]
