schema: pincal.closures/2
robot: 6-rus
urdf: 6-rus.urdf
units: {length: m, angle: rad}
measured_frame: platform
actuated_joints: [leg1_motor, leg2_motor, leg3_motor, leg4_motor, leg5_motor, leg6_motor]
closures:
- {name: leg1_spherical, type: point, frame1: leg1_tip, frame2: platform_anchor1}
- {name: leg2_spherical, type: point, frame1: leg2_tip, frame2: platform_anchor2}
- {name: leg3_spherical, type: point, frame1: leg3_tip, frame2: platform_anchor3}
- {name: leg4_spherical, type: point, frame1: leg4_tip, frame2: platform_anchor4}
- {name: leg5_spherical, type: point, frame1: leg5_tip, frame2: platform_anchor5}
- {name: leg6_spherical, type: point, frame1: leg6_tip, frame2: platform_anchor6}
output_joint: platform_joint
home:
  joints: {leg1_motor: 0.0, leg2_motor: 0.0, leg3_motor: 0.0, leg4_motor: 0.0, leg5_motor: 0.0, leg6_motor: 0.0}
workspace:
  joints:
    leg1_motor: [-0.5, 0.5]
    leg2_motor: [-0.5, 0.5]
    leg3_motor: [-0.5, 0.5]
    leg4_motor: [-0.5, 0.5]
    leg5_motor: [-0.5, 0.5]
    leg6_motor: [-0.5, 0.5]
