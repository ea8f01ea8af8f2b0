"""Errors that carry a one-line message for the user."""

from __future__ import annotations


class CommandError(Exception):
    """A command failed for a reason the user can fix; printed as one line.

    ``code`` is the process exit status, so that scripts can tell apart, say,
    "unknown destination" from "robot offline".
    """

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code
