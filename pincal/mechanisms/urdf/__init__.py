"""Any mechanism described by a URDF and its closure sidecar (serial arms and closed chains).

``mechanism.py`` implements the :class:`~pincal.mechanisms.Mechanism` contract,
``robot.py`` holds the robot object, ``robot_file.py`` its files, ``calibration.py``
its error model and fit, ``kinematics.py`` the batched kinematics, ``builders.py``
the shipped closed chains generated from their parameters and ``presets.py`` their
names. Nothing here knows another mechanism.
"""
