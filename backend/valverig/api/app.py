"""The FastAPI application: ``create_app(settings)``.

The API is mounted at /api/v1 (OpenAPI at /docs); the frontend is served at / for
whatever no route takes.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp

from valverig.config import Settings, get_settings
from valverig.db.models import utcnow
from valverig.db.session import make_engine, make_sessionmaker
from valverig.services.webhooks import Dispatcher
from valverig.version import SOFTWARE_VERSION

from . import admission, errors
from .event_hub import Hubs
from .frontend import mount_frontend
from .middleware import BodySizeLimitMiddleware
from .routes import (
    audit,
    auth,
    campaigns,
    device_models,
    devices,
    exports,
    health,
    jobs,
    lots,
    profiles,
    rigs,
    run_data,
    runs,
    stats,
    tokens,
    users,
    webhooks,
)
from .security import AppGuard
from .security_headers import SecurityHeadersMiddleware

API_PREFIX = "/api/v1"
SERVICE_CONNECTIONS = 20
POOL_TIMEOUT_S = 5.0
# a read's record of a token's use waits this long for SQLite's write lock, then is left
# for a later request (api.security._touch_now)
AUTH_BUSY_TIMEOUT_MS = 200
log = logging.getLogger("valverig.api")


class ValverigAPI(FastAPI):
    """FastAPI with the security headers outside everything, Starlette's error middleware
    included: the JSON 500 of the catch-all handler (api.errors) carries them too. (A
    middleware added with ``add_middleware`` runs inside that error middleware, so a 500
    from an unexpected exception would go out without them.)"""

    def build_middleware_stack(self) -> ASGIApp:
        return SecurityHeadersMiddleware(super().build_middleware_stack())


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for ``settings`` (default: the process's). The database must already be
    migrated (``valverig db upgrade``; ``valverig serve`` does it)."""
    settings = settings or get_settings()
    # sync routes run on AnyIO's thread pool (40 threads): the pool keeps a connection
    # for each busy thread instead of reconnecting under a burst of requests. At most
    # admission.ROUTE_SLOTS requests hold one at once, so a checkout never waits long; if
    # one does, the request gets a 503 (POOL_TIMEOUT_S), never a 500
    engine = make_engine(settings.database_url, connections=SERVICE_CONNECTIONS,
                         pool_timeout=POOL_TIMEOUT_S)
    # credentials are looked up on a pool of their own (api.admission): a burst of requests
    # without a valid credential never waits for, or takes, the routes' connections
    auth_engine = make_engine(settings.database_url, connections=admission.AUTH_CONNECTIONS,
                              max_overflow=0, pool_timeout=POOL_TIMEOUT_S,
                              busy_timeout_ms=AUTH_BUSY_TIMEOUT_MS)

    @asynccontextmanager
    async def lifespan(app_: FastAPI) -> AsyncIterator[None]:
        dispatcher = Dispatcher(
            app_.state.sessionmaker, allowed_hosts=settings.webhook_allowed_hosts,
            retry_first_s=settings.webhook_retry_first_s,
            retry_for_s=settings.webhook_retry_for_s,
            clock=lambda: app_.state.clock()).start()
        app_.state.webhooks = dispatcher
        yield
        dispatcher.stop()
        engine.dispose()
        auth_engine.dispose()

    app = ValverigAPI(
        title="valverig",
        version=SOFTWARE_VERSION,
        summary="Supervisory service of a hydraulic HIL test rig for quarter-turn valve "
                "actuators",
        description="Units are in every field name. Times are UTC, ISO 8601 with an offset. "
                    "Errors answer `{detail: [{loc, msg, type}]}`.",
        lifespan=lifespan,
        # every route: its declared role is enforced, a route without one is refused
        dependencies=[AppGuard],
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.sessionmaker = make_sessionmaker(engine)
    app.state.auth_engine = auth_engine
    app.state.auth_sessionmaker = make_sessionmaker(auth_engine)
    app.state.admission = admission.Admission(
        unauthenticated_per_address=settings.max_unauthenticated_per_address,
        sse_per_address=settings.max_sse_per_address)
    app.state.event_hubs = Hubs()
    # the time that decides token expiry and login throttling (tests replace it)
    app.state.clock = utcnow
    errors.install(app)
    for module in (health, auth, tokens, users, audit, profiles, device_models, devices, jobs,
                   lots, rigs, runs, campaigns, stats, webhooks):
        app.include_router(module.router, prefix=API_PREFIX)
    app.include_router(run_data.router, prefix=API_PREFIX)
    app.include_router(exports.router, prefix=API_PREFIX)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["GET", "POST", "PUT", "PATCH", "DELETE"],
                           allow_headers=["Authorization", "Content-Type", "If-Match",
                                          "X-CSRF-Token", "Last-Event-ID"],
                           expose_headers=["ETag", "Location", "Retry-After"])
    # before the routes, so an oversized body is refused before anything reads it
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_body_bytes)
    # the security headers wrap the whole stack (ValverigAPI): every answer carries them,
    # 413s and 500s included
    # the fallback: the frontend at / takes only what no route takes
    mount_frontend(app)
    return app
