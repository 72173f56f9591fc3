# The 6-UPS hydraulic hexapod of the spacecraft-docking motion simulator in
# "Kinematic calibration of a parallel robot based on L-infinity parameter
# estimation" (paper Table 1). The leg vectors of Table 1 equal
# a_i + t_home - b_i with t_home = (0, 0, 3091.2) mm, R_home = I.
#
# The paper gives no workspace or stroke. These defaults are pincal's choice
# for a robot of this size (legs of 4.30 m at home, platform joint radius
# 1.40 m): every pose of the workspace box, corners included, needs readings
# within +-822 mm, inside the +-900 mm stroke, and the scaled leg Jacobian's
# condition number stays below 2.2 (far from any singularity).
# leg_offsets are omitted: they default to the leg lengths at home, so that
# the readings are zero at home.
schema: pincal.hexapod/1
name: seed-hexapod
description: 6-UPS hydraulic hexapod, spacecraft-docking simulator (paper Table 1)
units: {length: mm, angle: deg}
platform_joints:
  - [1394.7, 122.0, 0.0]
  - [-591.7, 1268.8, 0.0]
  - [-803.0, 1146.8, 0.0]
  - [-803.0, -1146.8, 0.0]
  - [-591.7, -1268.8, 0.0]
  - [1394.7, -122.0, 0.0]
base_joints:
  - [2049.3, 3038.5, 0.0]
  - [1606.8, 3294.0, 0.0]
  - [-3656.1, 255.5, 0.0]
  - [-3656.1, -255.5, 0.0]
  - [1606.8, -3294.0, 0.0]
  - [2049.3, -3038.5, 0.0]
home_pose: [0.0, 0.0, 3091.2, 0.0, 0.0, 0.0]
stroke: [-900.0, 900.0]
workspace:
  x: [-300.0, 300.0]
  y: [-300.0, 300.0]
  z: [-250.0, 250.0]
  roll: [-8.0, 8.0]
  pitch: [-8.0, 8.0]
  yaw: [-10.0, 10.0]
