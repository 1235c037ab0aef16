"""The rig's torque controllers behind one interface: :func:`controller_step` is called once
per control period with the measurements and the sequencer's segment, by the offline
simulator and by the control worker alike (the same compiled code at the same rate).

- strategy A, ``flow_control``: gain-scheduled force loop with velocity feed-forward (sec. 3.2)
- strategy B, ``pressure_limitation``: Pstat + saturated scheduled PI, floor and pump bias (4.1)
"""

from .base import (
    NC,
    NO,
    O_DIR,
    O_DIST,
    O_FDES,
    O_I,
    O_MFEED,
    O_MREF,
    O_PREF,
    O_PSTAR,
    controller_init,
    controller_step,
    mref_at,
)

__all__ = [
    "NC", "NO", "O_DIR", "O_DIST", "O_FDES", "O_I", "O_MFEED", "O_MREF", "O_PREF", "O_PSTAR",
    "controller_init", "controller_step", "mref_at",
]
