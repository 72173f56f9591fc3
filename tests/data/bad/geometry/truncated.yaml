schema: pincal.hexapod/1
name: seed-hexapod
units: {length: mm, angle: deg}
description: 6-UPS hydraulic hexapod, spacecraft-docking simulator (paper Table 1)
platform_joints:
- [1394.7, 122.0, 0.0]
- [-591.7, 1268.8, 0.0]
- [-803.0, 1146.8, 0.0]
- [-803.0, -1146.8, 0.0]
- [-591.7, -1268.8, 0.0]
- [