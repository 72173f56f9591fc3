"""Mechanism-specific code. Each mechanism is a sibling folder; generic code
(``pincal.model``, ``pincal.error_models``, ``pincal.identify``) never imports it."""
