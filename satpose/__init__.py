"""satpose: monocular spacecraft pose estimation on SPEED / SPEED+ style data."""

__version__ = "0.1.0"
