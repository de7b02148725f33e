"""Toy core package vendored into the toy FMU by the build tests."""

from .dynamics import SCALE, step  # relative import: must survive vendoring

__all__ = ["SCALE", "step"]
