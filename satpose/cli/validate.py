"""`satpose validate` (placeholder until the data layer lands)."""

from __future__ import annotations

from satpose.errors import SatposeError


def command() -> None:
    """Check a dataset."""
    raise SatposeError("validate is not available yet")
