"""The one exception type that the CLI turns into a one-line message."""

from __future__ import annotations


class SatposeError(Exception):
    """A user-facing error: bad input, a missing file, an impossible request.

    The message should name the file (if any) and the problem in one line.
    """


class SatposeWarning(UserWarning):
    """A user-facing warning: input that works but is probably not what was meant.

    The CLI prints it as one line ``warning: ...``; the message names the file.
    """
