# The simulated robot's TRUE geometry (paper Table 4 errors, gains off by 1-3 %):
# what a calibration should find; the tracker frames are per session and not here
schema: pincal.hexapod/1
name: docking-hexapod (true)
units: {length: mm, angle: deg}
description: the paper's hexapod with motor-revolution readings (5 mm/rev)
platform_joints:
- [1394.6978, 122.4847, -0.2434]
- [-591.352, 1269.2883, 0.0272]
- [-803.0608, 1147.081, -0.2419]
- [-802.9078, -1146.7374, 0.5021]
- [-592.063, -1268.7668, 0.2284]
- [1394.1325, -121.7342, -0.2808]
base_joints:
- [2049.4174, 3038.4287, 0.3533]
- [1606.3283, 3293.7653, -0.3357]
- [-3656.5434, 255.0502, 0.1544]
- [-3656.3544, -255.2797, 0.2641]
- [1607.6176, -3294.2109, 0.0592]
- [2049.3317, -3038.6722, 0.096]
home_pose: [0.0, 0.0, 3091.2, 0.0, 0.0, 0.0]
leg_offsets: [4300.16996793288, 4299.92300193876, 4300.2856691607, 4299.68276468248, 4299.66690630697,
  4300.30096670018]
actuators:
  reading_unit: rev
  gains: [5.08673530297436, 4.91483080790188, 4.87105291629175, 5.14046695558606, 4.93267600422178, 4.88489512733014]
stroke: [-180.0, 180.0]
workspace:
  x: [-300.0, 300.0]
  y: [-300.0, 300.0]
  z: [-250.0, 250.0]
  roll: [-8.0, 8.0]
  pitch: [-8.0, 8.0]
  yaw: [-10.0, 10.0]
