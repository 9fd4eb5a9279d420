"""Errors of the cost learner."""

from __future__ import annotations

from gcl.errors import UserError


class UnboundedObjectiveError(UserError):
    """The sample-based IOC objective diverged to −∞ (paper §4.3: without the demos in the
    background batch the objective "can become unbounded and frequently does in practice")."""
