"""Errors raised by assemblykit.

Every error a user can provoke with bad input is a subclass of :class:`AssemblyKitError`
*and* of ``ValueError`` (or ``KeyError`` for lookups), so ``except ValueError`` keeps working
for callers that do not know this module.
"""

from __future__ import annotations


class AssemblyKitError(Exception):
    """Base class of every error raised on purpose by assemblykit."""


class DataError(AssemblyKitError, ValueError):
    """Input data has the wrong shape, dtype, range or content."""


class FormatError(DataError):
    """A file or stream does not follow the expected format.

    The message names the file (or stream), the field and the expected form.
    """


class UnknownNameError(AssemblyKitError, ValueError):
    """A name (model, encoding, dataset, scene, strategy) is not registered."""


class ConfigError(AssemblyKitError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class SafetyError(AssemblyKitError, RuntimeError):
    """A safety limit was violated and the controller stopped."""
