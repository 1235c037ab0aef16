"""Routers, one module per resource; thin: validate, call a service, shape the answer."""
