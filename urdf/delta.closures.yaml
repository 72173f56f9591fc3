schema: pincal.closures/2
robot: delta
urdf: delta.urdf
units: {length: m, angle: rad}
measured_frame: tool
actuated_joints: [arm1_motor, arm2_motor, arm3_motor]
closures:
- {name: arm1a_spherical, type: point, frame1: arm1a_tip, frame2: platform_anchor1}
- {name: arm1b_spherical, type: point, frame1: arm1b_tip, frame2: platform_anchor2}
- {name: arm2a_spherical, type: point, frame1: arm2a_tip, frame2: platform_anchor3}
- {name: arm2b_spherical, type: point, frame1: arm2b_tip, frame2: platform_anchor4}
- {name: arm3a_spherical, type: point, frame1: arm3a_tip, frame2: platform_anchor5}
- {name: arm3b_spherical, type: point, frame1: arm3b_tip, frame2: platform_anchor6}
output_joint: platform_joint
home:
  joints: {arm1_motor: 0.0, arm2_motor: 0.0, arm3_motor: 0.0}
workspace:
  joints:
    arm1_motor: [-0.5, 0.6]
    arm2_motor: [-0.5, 0.6]
    arm3_motor: [-0.5, 0.6]
rot_weight: 0.1
