schema: pincal.closures/2
robot: 6-pus
urdf: 6-pus.urdf
units: {length: m, angle: rad}
measured_frame: platform
actuated_joints: [leg1_slider, leg2_slider, leg3_slider, leg4_slider, leg5_slider, leg6_slider]
closures:
- {name: leg1_spherical, type: point, frame1: leg1_tip, frame2: platform_anchor1}
- {name: leg2_spherical, type: point, frame1: leg2_tip, frame2: platform_anchor2}
- {name: leg3_spherical, type: point, frame1: leg3_tip, frame2: platform_anchor3}
- {name: leg4_spherical, type: point, frame1: leg4_tip, frame2: platform_anchor4}
- {name: leg5_spherical, type: point, frame1: leg5_tip, frame2: platform_anchor5}
- {name: leg6_spherical, type: point, frame1: leg6_tip, frame2: platform_anchor6}
output_joint: platform_joint
home:
  joints: {leg1_slider: 0.0, leg2_slider: 0.0, leg3_slider: 0.0, leg4_slider: 0.0, leg5_slider: 0.0, leg6_slider: 0.0}
workspace:
  joints:
    leg1_slider: [-0.08, 0.08]
    leg2_slider: [-0.08, 0.08]
    leg3_slider: [-0.08, 0.08]
    leg4_slider: [-0.08, 0.08]
    leg5_slider: [-0.08, 0.08]
    leg6_slider: [-0.08, 0.08]
