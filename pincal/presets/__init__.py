"""Geometry files shipped with pincal, loadable by name."""
