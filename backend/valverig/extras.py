"""Optional dependencies: the extras of ``pip install 'valverig[...]'``.

SQLite and the local campaign executor need nothing beyond the core install; PostgreSQL
(``postgres``) and a Dask cluster (``dask``) do. A missing one is reported as one sentence
naming the extra to install, not as an ImportError from deep inside SQLAlchemy or Dask.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType


@dataclass(frozen=True)
class Extra:
    """One optional extra: its name in pyproject.toml and the module that proves it is in."""

    name: str
    module: str
    purpose: str


POSTGRES = Extra("postgres", "psycopg", "a PostgreSQL database (postgresql+psycopg://...)")
DASK = Extra("dask", "distributed", "a Dask scheduler (VALVERIG_DASK_SCHEDULER)")


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message says which extra brings it.

    An ImportError, so that code which already handles a failed import still does."""

    def __init__(self, extra: Extra) -> None:
        super().__init__(
            f"{extra.purpose} needs the Python package {extra.module!r}, which is not "
            f"installed: pip install 'valverig[{extra.name}]'", name=extra.module)
        self.extra = extra


def is_missing(err: ImportError, extra: Extra) -> bool:
    """Whether ``err`` is the extra's own top-level module not being found (and not some
    other import failing inside it)."""
    missing = getattr(err, "name", None) or ""
    return (isinstance(err, ModuleNotFoundError)
            and missing.split(".")[0] == extra.module.split(".")[0])


def require(extra: Extra) -> ModuleType:
    """Import the extra's module, or raise :class:`MissingExtraError`."""
    try:
        return importlib.import_module(extra.module)
    except ModuleNotFoundError as err:
        if not is_missing(err, extra):
            raise
        raise MissingExtraError(extra) from None
