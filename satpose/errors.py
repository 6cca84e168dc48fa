"""The one exception type that the CLI turns into a one-line message."""

from __future__ import annotations


class SatposeError(Exception):
    """A user-facing error: bad input, a missing file, an impossible request.

    The message should name the file (if any) and the problem in one line.
    """
