schema: pincal.closures/2
robot: five-bar
urdf: five-bar.urdf
units: {length: m, angle: rad}
measured_frame: tip_a
actuated_joints: [motor_a, motor_b]
closures:
- name: tip_pin
  type: point
  frame1: tip_a
  frame2: tip_b
  components: [x, y]
home:
  joints: {motor_a: 0.0, motor_b: 0.0}
workspace:
  joints:
    motor_a: [-0.45, 0.45]
    motor_b: [-0.45, 0.45]
rot_weight: 0.2
planar: 'the mechanism moves in the x-y plane: its calibration parameters are the in-plane ones'
calibration_parameters:
- joint: motor_a
  components: [tx, ty, rz]
- joint: elbow_a
  components: [tx, ty, rz]
- joint: motor_b
  components: [tx, ty, rz]
- joint: elbow_b
  components: [tx, ty, rz]
- anchor: tip_pin
  side: 1
  components: [x, y]
- anchor: tip_pin
  side: 2
  components: [x, y]
- {offset: motor_a}
- {offset: motor_b}
