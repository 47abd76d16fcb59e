"""Typed errors for bad input and bad output targets.

A lost detection is data, never an exception. These exceptions are for input that cannot be used at
all (a file that is not a video, a take of the wrong version) and for outputs that cannot be written.
Each message names the offending thing with its actual and expected value, so that the command line
can print it as one line (``mocap2anim: error: <message>``) and exit with code 2, and the Blender
add-on can pass it to ``self.report({'ERROR'}, ...)``.
"""

from __future__ import annotations

__all__ = [
    "Mocap2AnimError",
    "InputError",
    "TakeFormatError",
    "OutputError",
    "NotAvailableError",
]


class Mocap2AnimError(Exception):
    """Base class of every error that the command line reports as one line."""


class InputError(Mocap2AnimError, ValueError):
    """An input file or folder that cannot be read as what it should be."""


class TakeFormatError(InputError):
    """A take (in memory or on disk) that breaks the take format.

    Parameters
    ----------
    field : str
        Dotted path of the offending field, e.g. ``"head.quat_wxyz"``.
    problem : str
        What is wrong, stating the actual and the expected value.
    """

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


class OutputError(Mocap2AnimError, OSError):
    """An output that cannot be written (exists without --force, folder missing or not writable)."""


class NotAvailableError(Mocap2AnimError):
    """A feature of the command-line vocabulary that this version does not implement yet."""
