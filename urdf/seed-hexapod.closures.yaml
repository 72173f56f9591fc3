schema: pincal.closures/2
robot: seed-hexapod
urdf: seed-hexapod.urdf
units: {length: m, angle: rad}
measured_frame: platform_joint
actuated_joints: [leg1_prismatic, leg2_prismatic, leg3_prismatic, leg4_prismatic, leg5_prismatic, leg6_prismatic]
closures:
- {name: leg1_spherical, type: point, frame1: leg1_tip, frame2: platform_anchor1}
- {name: leg2_spherical, type: point, frame1: leg2_tip, frame2: platform_anchor2}
- {name: leg3_spherical, type: point, frame1: leg3_tip, frame2: platform_anchor3}
- {name: leg4_spherical, type: point, frame1: leg4_tip, frame2: platform_anchor4}
- {name: leg5_spherical, type: point, frame1: leg5_tip, frame2: platform_anchor5}
- {name: leg6_spherical, type: point, frame1: leg6_tip, frame2: platform_anchor6}
output_joint: platform_joint
home:
  output_xyz: [0.0, 0.0, 3.0911999999999997]
  output_rpy: [0.0, 0.0, 0.0]
mechanism:
  type: hexapod
  name: seed-hexapod
  home_pose: [0.0, 0.0, 3.0911999999999997, 0.0, 0.0, 0.0]
  stroke: [-0.9, 0.9]
  workspace:
    x: [-0.3, 0.3]
    y: [-0.3, 0.3]
    z: [-0.25, 0.25]
    roll: [-0.13962634015954636, 0.13962634015954636]
    pitch: [-0.13962634015954636, 0.13962634015954636]
    yaw: [-0.17453292519943295, 0.17453292519943295]
  pose_convention: q = [x, y, z, roll, pitch, yaw], R = Rz(yaw) Ry(pitch) Rx(roll)
  reading_convention: s_i = (|R a_i + t - b_i| - l0_i) / k_i; prismatic joint value = k_i s_i
  reading_unit: m
  actuator_gains: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
calibration_parameters:
- joint: leg1_prismatic
  components: [tz]
- anchor: leg1_spherical
  side: 2
  components: [x, y, z]
- joint: leg1_u1
  components: [tx, ty, tz]
- joint: leg2_prismatic
  components: [tz]
- anchor: leg2_spherical
  side: 2
  components: [x, y, z]
- joint: leg2_u1
  components: [tx, ty, tz]
- joint: leg3_prismatic
  components: [tz]
- anchor: leg3_spherical
  side: 2
  components: [x, y, z]
- joint: leg3_u1
  components: [tx, ty, tz]
- joint: leg4_prismatic
  components: [tz]
- anchor: leg4_spherical
  side: 2
  components: [x, y, z]
- joint: leg4_u1
  components: [tx, ty, tz]
- joint: leg5_prismatic
  components: [tz]
- anchor: leg5_spherical
  side: 2
  components: [x, y, z]
- joint: leg5_u1
  components: [tx, ty, tz]
- joint: leg6_prismatic
  components: [tz]
- anchor: leg6_spherical
  side: 2
  components: [x, y, z]
- joint: leg6_u1
  components: [tx, ty, tz]
