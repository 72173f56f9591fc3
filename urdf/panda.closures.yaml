# The Franka Emika Panda of the PyPI package example-robot-data as a pincal robot: a
# redundant serial arm (7 revolute joints, no closures); the fingers are held (FIXED).
# pip install 'pincal[robots]' brings the URDF.
schema: pincal.closures/2
robot: panda
urdf: example-robot-data:robots/panda_description/urdf/panda.urdf
units: {length: m, angle: rad}
measured_frame: panda_hand_tcp
actuated_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
  panda_joint6, panda_joint7]
closures: []
joint_types: {panda_finger_joint1: FIXED, panda_finger_joint2: FIXED}
home:
  joints: {panda_joint1: 0.0, panda_joint2: -0.785, panda_joint3: 0.0, panda_joint4: -2.356,
    panda_joint5: 0.0, panda_joint6: 1.571, panda_joint7: 0.785}
