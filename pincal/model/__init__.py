"""Generic closed-chain models on Pinocchio (no mechanism-specific code, no files)."""

from pincal.model.closed_chain import ClosedChainModel
from pincal.model.closures import Closure, ClosureSpec, closure_spec_from_dict

__all__ = ["ClosedChainModel", "Closure", "ClosureSpec", "closure_spec_from_dict"]
