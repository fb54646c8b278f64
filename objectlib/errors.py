"""Errors of the object library."""

from __future__ import annotations

from planner.errors import PlannerError


class DecompositionError(PlannerError):
    """The convex decomposition crashed, timed out or returned no usable convex part."""
