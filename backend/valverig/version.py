"""The software version recorded with every run and reported by ``/health``."""

from __future__ import annotations

from importlib import metadata

from . import __version__


def software_version() -> str:
    # the installed distribution's metadata wins, so an installed build reports what it is
    try:
        return metadata.version("valverig")
    except metadata.PackageNotFoundError:
        return __version__


SOFTWARE_VERSION = software_version()
