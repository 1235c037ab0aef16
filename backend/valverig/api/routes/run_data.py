"""/runs/{id}/trace, trace.csv, events (SSE) and can.blf: a run's data, also while it runs."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse

from valverig.api.deps import IdPath, SessionDep
from valverig.api.routing import StrictJSONRoute
from valverig.api.run_events import json_values, run_events
from valverig.api.schemas.run_data import TraceWindow
from valverig.api.security import require
from valverig.api.streaming import event_stream
from valverig.db import artifacts, rundata
from valverig.db.errors import InvalidError, NotFoundError
from valverig.errors import Issue
from valverig.reports import trace_csv
from valverig.services import trace_view

router = APIRouter(prefix="/runs", tags=["run data"], route_class=StrictJSONRoute)

MAX_POINTS_CAP = 20_000
CAN_LOG = "can.blf"
_NOT_FOUND = {404: {"description": "no such run (or, for can.blf, no CAN log stored)"}}


def _channel_list(values: list[str] | None) -> list[str] | None:
    out = [v.strip() for item in values or [] for v in item.split(",") if v.strip()]
    return out or None


@router.get("/{run_id}/trace", response_model=TraceWindow, responses=_NOT_FOUND,
            dependencies=[require("viewer")])
def get_trace(
    run_id: IdPath,
    session: SessionDep,
    channels: Annotated[list[str] | None, Query(description="channel names, comma-separated "
                        "or repeated; default all (time_s always comes first)")] = None,
    max_points: Annotated[int, Query(ge=2, le=MAX_POINTS_CAP, description="at most this "
                          "many points per channel")] = 2000,
    t0_s: Annotated[float | None, Query(allow_inf_nan=False,
                                        description="window start (time_s)")] = None,
    t1_s: Annotated[float | None, Query(allow_inf_nan=False,
                                        description="window end (time_s)")] = None,
) -> Response:
    """A window of the trace for plotting: full resolution when it holds at most
    ``max_points`` samples, else min/max-decimated (each bucket keeps every channel's
    minimum and maximum in time order, so spikes survive). Works while the run runs."""
    w = trace_view.trace_window(session, run_id, channels=_channel_list(channels),
                                max_points=max_points, t0_s=t0_s, t1_s=t1_s)
    # straight to JSON: no model validation of up to 20,000 x N numbers
    return JSONResponse({"channels": {k: json_values(v) for k, v in w.channels.items()},
                         "units": w.units, "decimated": w.decimated, "t0_s": w.t0_s,
                         "t1_s": w.t1_s, "samples": w.samples})


@router.get("/{run_id}/trace.csv", response_class=StreamingResponse, dependencies=[
    require("viewer")], responses={200: {"content": {"text/csv": {}}}, **_NOT_FOUND})
def get_trace_csv(run_id: IdPath, request: Request, session: SessionDep) -> StreamingResponse:
    """The whole trace at full resolution, streamed chunk by chunk. One header row names
    each column with its unit in brackets (``time_s [s],angle_deg [deg],torque_nm [N·m],
    ...``), then one row per sample (comma-separated, ``.`` decimal point, CRLF line ends,
    UTF-8). A channel the rig did not measure in the run (every sample NaN: strategy B's
    ``supply_pressure_bar``) is left out. While the run runs, it holds what has been stored
    so far."""
    info = rundata.trace_info(session, run_id)
    if not info.channels:
        state = rundata.run_state(session, run_id)
        raise NotFoundError([Issue(("run_id",), f"run {run_id} ({state.status}) has no trace "
                                   "yet")], where="path", type="trace_missing")
    factory = request.app.state.sessionmaker
    names = trace_csv.measured(rundata.pick_channels(info, None), (
        c.channels for c in rundata.iter_chunks(factory, run_id, channels=info.channels)))

    def body() -> Iterator[str]:
        yield trace_csv.header(names, info.units)
        for chunk in rundata.iter_chunks(factory, run_id, channels=names):
            yield trace_csv.rows(chunk.channels, names)

    return StreamingResponse(body(), media_type="text/csv; charset=utf-8", headers={
        "Content-Disposition": f'attachment; filename="run-{run_id}-trace.csv"'})


def _after_seq(last_event_id: str | None) -> int:
    if last_event_id is None or not last_event_id.strip():
        return -1
    try:
        value = int(last_event_id.strip())
    except ValueError:
        value = -2
    # a chunk's seq is a database integer: beyond it no chunk exists (and the query with it
    # would overflow the driver mid-stream)
    if value < -1 or value > 2_147_483_647:
        raise InvalidError([Issue(("Last-Event-ID",), f"{last_event_id!r} is not an event id "
                                  "of this stream (the seq of a trace chunk)")], where="header")
    return value


@router.get("/{run_id}/events", response_class=StreamingResponse, dependencies=[
    require("viewer")], responses={200: {"content": {"text/event-stream": {}}}, **_NOT_FOUND,
                                   429: {"description": "too many streams from this address"}})
def get_run_events(
    run_id: IdPath,
    request: Request,
    session: SessionDep,
    last_event_id: Annotated[str | None, Header(alias="Last-Event-ID", description="resume "
                             "after this chunk (sent by EventSource on reconnect)")] = None,
) -> StreamingResponse:
    """Server-Sent Events: ``status`` on connect and on every change, ``channels`` once,
    ``samples`` (id = the last chunk seq contained) about 10 times a second while the run
    runs; ``Last-Event-ID`` resumes without gaps or repeats; ends with the final status.
    The format is described in :mod:`valverig.api.run_events`. At most
    ``VALVERIG_MAX_SSE_PER_ADDRESS`` streams per client address (429 beyond)."""
    after = _after_seq(last_event_id)
    rundata.run_state(session, run_id)  # 404 before the stream starts
    stream = run_events(request.app.state.sessionmaker, run_id, after_seq=after,
                        is_disconnected=request.is_disconnected,
                        hub=request.app.state.event_hubs)
    return event_stream(request, stream)


@router.get(f"/{{run_id}}/{CAN_LOG}", response_class=Response, dependencies=[
    require("viewer")], responses={200: {"content": {"application/octet-stream": {}}},
                                   **_NOT_FOUND})
def get_can_log(run_id: IdPath, session: SessionDep) -> Response:
    """The run's raw CAN traffic (python-can BLF), decodable with ``rig.dbc``; 404 when the
    run has none (yet: its worker stores it when the run ends)."""
    art = artifacts.get(session, run_id=run_id, kind=CAN_LOG)
    return Response(art.data, media_type=art.media_type, headers={
        "Content-Disposition": f'attachment; filename="run-{run_id}.blf"'})
