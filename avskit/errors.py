"""Errors a user can cause (bad names, bad files, bad options).

The CLI turns every :class:`AvskitError` into one line on stderr and exit code 2;
anything else is a bug and exits 3.
"""
from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    """Process exit codes, modelled on pytest's."""

    OK = 0
    FAILURES = 1
    USAGE = 2
    INTERNAL = 3


class AvskitError(Exception):
    """A user error: bad input, unknown name, missing file. Printed as one line."""


class UnknownComponentError(AvskitError, KeyError):
    """A component name that no loaded plugin registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class SceneError(AvskitError):
    """A Scene that violates its contract (DESIGN §2)."""


class DatasetError(AvskitError):
    """A dataset file that is missing or malformed."""


class OptionError(AvskitError):
    """A component option (``-o NAME=VALUE``) that is unknown or has a bad value."""


class CheckpointError(AvskitError):
    """A model checkpoint that is missing, corrupt or of the wrong shape."""


class MissingExtraError(AvskitError):
    """A component that needs an optional extra (``pip install avskit[...]``)."""
