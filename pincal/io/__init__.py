"""File formats: geometry YAML, unit-suffixed CSV tables, atomic writes.

Nothing here computes kinematics; these modules only turn files into arrays in
SI units (and back), with errors that name the file, row and column.
"""
