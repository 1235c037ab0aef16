"""Helpers shared by the tests (one place): accounts and clients, API bodies, a served app,
the browser kit, the worker's fakes, campaign set-ups, PostgreSQL schemas, the Compose file
and the physics reference implementation."""
