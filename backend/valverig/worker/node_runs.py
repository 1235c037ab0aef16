"""The simulated rig node's side channel: what it needs that a real rig's I/O does not.

A real rig needs nothing but frames: the device under test is physical. A simulated rig
must know the device's model, the rig's parameters and the run's seed. The worker announces
the run in its ``RigArm`` frame (run id and seed); the simulated node reads that run's
stored snapshot from the database (``VALVERIG_DATABASE_URL``) and builds the same
:class:`~valverig.physics.simulate.RunSpec` as ``valverig simulate`` would
(:func:`valverig.snapshot.run_spec`). The worker's real-hardware path never uses this.
"""

from __future__ import annotations

import os
from typing import Any

from sqlalchemy import Engine, select

from ..db.models import Run
from ..physics.simulate import RunSpec
from ..snapshot import read_snapshot


class NodeSetupError(RuntimeError):
    """The run announced cannot be set up on this node (in words, for its console and its
    status's fault bit)."""


class SnapshotLoader:
    """``loader(run_id, seed)``: the RunSpec of a stored run for the node of rig ``rig``."""

    def __init__(self, engine: Engine, rig: str) -> None:
        self.engine = engine
        self.rig = rig

    def __call__(self, run_id: int, seed: int) -> RunSpec:
        try:
            with self.engine.connect() as conn:
                snapshot: Any = conn.execute(select(Run.__table__.c.snapshot)
                                             .where(Run.id == run_id)).scalar()
        except Exception as err:
            raise NodeSetupError(f"run {run_id}: the database cannot be read: "
                                 f"{str(err).splitlines()[0]}") from err
        if snapshot is None:
            raise NodeSetupError(f"run {run_id} does not exist in the database")
        try:
            snap = read_snapshot(snapshot)
        except Exception as err:
            raise NodeSetupError(f"run {run_id}: its snapshot cannot be read: "
                                 f"{type(err).__name__}: {err}") from err
        if snap.rig.name is not None and snap.rig.name != self.rig:
            raise NodeSetupError(f"run {run_id} was queued for rig {snap.rig.name!r}, not for "
                                 f"this node's rig {self.rig!r}")
        try:
            return snap.setup().run_spec(seed=seed)
        except Exception as err:
            raise NodeSetupError(f"run {run_id}: its snapshot cannot be simulated: "
                                 f"{type(err).__name__}: {err}") from err


def raise_priority(niceness: int = -10) -> bool:
    """Raise this process's scheduling priority (a control loop or a rig node sharing its
    machine with a browser and a web service); False where the OS does not allow it (an
    unprivileged user), which is fine."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, niceness)
    except (AttributeError, OSError):
        return False
    return True
