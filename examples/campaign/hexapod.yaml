# Nominal geometry of the example campaign: the paper's robot (Table 1), actuators
# reporting motor revolutions, 5 mm each (written by tools/make_example_campaign.py)
schema: pincal.hexapod/1
name: docking-hexapod
units: {length: mm, angle: deg}
description: the paper's hexapod with motor-revolution readings (5 mm/rev)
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
leg_offsets: [4299.99893604638, 4300.04124747659, 4300.01310928234, 4300.01310928234, 4300.04124747659,
  4299.99893604638]
actuators:
  reading_unit: rev
  gains: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
stroke: [-180.0, 180.0]
workspace:
  x: [-300.0, 300.0]
  y: [-300.0, 300.0]
  z: [-250.0, 250.0]
  roll: [-8.0, 8.0]
  pitch: [-8.0, 8.0]
  yaw: [-10.0, 10.0]
