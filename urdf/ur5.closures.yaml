# The UR5 of the PyPI package example-robot-data as a pincal robot: a serial arm
# (no closures), the six revolute joints actuated, the instrument sees tool0.
# pip install 'pincal[robots]' brings the URDF.
schema: pincal.closures/2
robot: ur5
urdf: example-robot-data:robots/ur_description/urdf/ur5_robot.urdf
units: {length: m, angle: rad}
measured_frame: tool0
actuated_joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
  wrist_2_joint, wrist_3_joint]
closures: []
home:
  joints: {shoulder_pan_joint: 0.0, shoulder_lift_joint: -1.5708, elbow_joint: 1.5708,
    wrist_1_joint: -1.5708, wrist_2_joint: -1.5708, wrist_3_joint: 0.0}
workspace:
  joints:
    shoulder_pan_joint: [-2.5, 2.5]
    shoulder_lift_joint: [-2.6, -0.5]
    elbow_joint: [0.4, 2.6]
    wrist_1_joint: [-3.0, 0.0]
    wrist_2_joint: [-2.8, -0.3]
    wrist_3_joint: [-3.0, 3.0]
