"""Errors a user can act on.

Every error that the CLI turns into one clear line (and a non-zero exit) derives
from :class:`FvrsError`. Those that are about a bad value also derive from
``ValueError`` so that generic callers (Gymnasium checkers, user code) can catch
them the usual way.
"""

from __future__ import annotations


class FvrsError(Exception):
    """Base class of the errors fvrs reports as one line, without a traceback."""


class ConfigError(FvrsError, ValueError):
    """A bad option or scene configuration (unknown example, start off the table, ...)."""


class InvalidActionError(FvrsError, ValueError):
    """An action of the wrong shape or with non-finite values; the simulation was not stepped."""


class MissingDependencyError(FvrsError, ImportError):
    """An optional dependency (Ray, a Vulkan device, ...) is not available."""
