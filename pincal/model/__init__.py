"""Generic closed-chain models on Pinocchio (no mechanism-specific code)."""

from pincal.model.closed_chain import (
    ClosedChainModel,
    Closure,
    ClosureSpec,
    read_closure_spec,
    write_closure_spec,
)

__all__ = ["ClosedChainModel", "Closure", "ClosureSpec", "read_closure_spec", "write_closure_spec"]
