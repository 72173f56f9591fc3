"""Error models: residuals and Jacobians over named, unit-carrying parameters.

An :class:`ErrorModel` maps a parameter correction ``delta`` (SI units) and
actuator readings to predicted output poses, and gives the Jacobian of the
pose with respect to ``delta``. Generic models live here; mechanism-specific
ones (the hexapod's ``physical`` and ``seed60``) live with their mechanism.
"""

from pincal.error_models.base import ErrorModel, Parameter

__all__ = ["ErrorModel", "Parameter"]
