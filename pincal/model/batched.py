"""A vectorised evaluator of a Pinocchio kinematic tree with loop closures (placeholder)."""

from __future__ import annotations

__all__ = ["BatchedChain", "UnsupportedJoint"]


class UnsupportedJoint(Exception):
    """The model has a joint the evaluator does not cover."""


class BatchedChain:
    def __init__(self, chain) -> None:  # noqa: ANN001
        raise UnsupportedJoint("not yet")
