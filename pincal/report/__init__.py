"""Figures, the 3-D scene and HTML reports."""
