<?xml version="1.0"?>
<!--
  pincal: a 6-UPS Gough-Stewart platform as six U-P-S chains.

  Parameterised by a geometry file (schema pincal.hexapod/1, any units it allows):
    xacro hexapod.urdf.xacro geometry:=/abs/path/geometry.yaml robot_name:=my-hexapod

  Each leg i: revolute legi_u1 (axis x) and revolute legi_u2 (axis y) form the
  universal joint at b_i; the U joint frame is turned so that its z axis is the
  leg direction at the home pose (the U joint is then far from gimbal lock).
  The actuated prismatic joint legi_prismatic slides along that z axis; its
  placement holds the leg offset l0_i, so the rod tip frame legi_tip sits at
  b_i + (l0_i + s_i) * u_i. The spherical joint at a_i closes the loop between
  legi_tip and platform_anchori; URDF cannot hold loops, so the closures are
  listed in the sidecar <robot>.closures.yaml written next to the URDF.
  The platform hangs from the base on a floating joint (its pose is the robot's
  output).
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="$(arg robot_name)">
  <xacro:arg name="geometry" default=""/>
  <xacro:arg name="robot_name" default="hexapod"/>

  <xacro:property name="g" value="${xacro.load_yaml(xacro.arg('geometry'))}"/>
  <xacro:property name="lu" value="${dict(m=1.0, mm=0.001, um=1e-6)[g['units']['length']]}"/>
  <xacro:property name="au" value="${dict(rad=1.0, deg=pi / 180.0, mrad=0.001)[g['units']['angle']]}"/>
  <xacro:property name="A" value="${[[v * lu for v in row] for row in g['platform_joints']]}"/>
  <xacro:property name="B" value="${[[v * lu for v in row] for row in g['base_joints']]}"/>
  <xacro:property name="T" value="${[v * lu for v in g['home_pose'][0:3]]}"/>
  <xacro:property name="cr" value="${cos(g['home_pose'][3] * au)}"/>
  <xacro:property name="sr" value="${sin(g['home_pose'][3] * au)}"/>
  <xacro:property name="cp" value="${cos(g['home_pose'][4] * au)}"/>
  <xacro:property name="sp" value="${sin(g['home_pose'][4] * au)}"/>
  <xacro:property name="cy" value="${cos(g['home_pose'][5] * au)}"/>
  <xacro:property name="sy" value="${sin(g['home_pose'][5] * au)}"/>
  <!-- R = Rz(yaw) Ry(pitch) Rx(roll), paper eq. 2 -->
  <xacro:property name="R" value="${[[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                                      [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                                      [-sp, cp * sr, cp * cr]]}"/>
  <!-- home leg vectors R a_i + t - b_i -->
  <xacro:property name="V" value="${[[R[r][0] * A[i][0] + R[r][1] * A[i][1] + R[r][2] * A[i][2] + T[r] - B[i][r]
                                       for r in python.range(3)] for i in python.range(6)]}"/>
  <xacro:property name="L" value="${[sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) for v in V]}"/>
  <xacro:property name="L0" value="${[v * lu for v in g['leg_offsets']] if g.get('leg_offsets') else L}"/>
  <!-- Actuators: leg length = l0 + k * reading; the prismatic joint's value is k * reading [m]. -->
  <xacro:property name="act" value="${g['actuators'] if 'actuators' in g else None}"/>
  <xacro:property name="ru_len" value="${act is None or act['reading_unit'] in ['m', 'mm', 'um']}"/>
  <xacro:property name="plat_r" value="${max([sqrt(a[0] ** 2 + a[1] ** 2) for a in A])}"/>
  <xacro:property name="base_r" value="${max([sqrt(b[0] ** 2 + b[1] ** 2) for b in B])}"/>
  <xacro:property name="leg_r" value="${0.012 * (plat_r + base_r)}"/>

  <material name="base_grey"><color rgba="0.45 0.47 0.50 1"/></material>
  <material name="platform_blue"><color rgba="0.20 0.42 0.75 1"/></material>
  <material name="cylinder_dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="rod_silver"><color rgba="0.80 0.80 0.82 1"/></material>
  <material name="joint_orange"><color rgba="0.95 0.55 0.15 1"/></material>

  <xacro:macro name="small_inertia">
    <inertial>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </xacro:macro>

  <link name="base">
    <xacro:small_inertia/>
    <visual>
      <origin xyz="0 0 ${-0.0075 * base_r}" rpy="0 0 0"/>
      <geometry><cylinder radius="${1.08 * base_r}" length="${0.015 * base_r}"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <link name="platform">
    <xacro:small_inertia/>
    <visual>
      <origin xyz="0 0 ${0.02 * plat_r}" rpy="0 0 0"/>
      <geometry><cylinder radius="${1.1 * plat_r}" length="${0.04 * plat_r}"/></geometry>
      <material name="platform_blue"/>
    </visual>
  </link>
  <joint name="platform_joint" type="floating">
    <parent link="base"/>
    <child link="platform"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <xacro:macro name="leg" params="i">
    <xacro:property name="n" value="${i + 1}"/>
    <xacro:property name="u" value="${[c / L[i] for c in V[i]]}"/>
    <!-- U-joint frame: Ry(beta) Rx(alpha) maps z onto the home leg direction u -->
    <xacro:property name="alpha" value="${-asin(u[1])}"/>
    <xacro:property name="beta" value="${atan2(u[0], u[2])}"/>
    <xacro:property name="l0" value="${L0[i]}"/>
    <xacro:property name="k" value="${(act['gains'][i] if act is not None and act.get('gains') else 1.0) * (1.0 if ru_len else lu)}"/>
    <xacro:property name="su" value="${lu if ru_len else 1.0}"/>

    <link name="leg${n}_cross">
      <xacro:small_inertia/>
      <visual>
        <geometry><sphere radius="${1.6 * leg_r}"/></geometry>
        <material name="joint_orange"/>
      </visual>
    </link>
    <joint name="leg${n}_u1" type="revolute">
      <parent link="base"/>
      <child link="leg${n}_cross"/>
      <origin xyz="${B[i][0]} ${B[i][1]} ${B[i][2]}" rpy="${alpha} ${beta} 0"/>
      <axis xyz="1 0 0"/>
      <limit lower="${-pi / 3}" upper="${pi / 3}" effort="1e6" velocity="10"/>
    </joint>

    <link name="leg${n}_cylinder">
      <xacro:small_inertia/>
      <visual>
        <origin xyz="0 0 ${0.3 * l0}" rpy="0 0 0"/>
        <geometry><cylinder radius="${leg_r}" length="${0.6 * l0}"/></geometry>
        <material name="cylinder_dark"/>
      </visual>
    </link>
    <joint name="leg${n}_u2" type="revolute">
      <parent link="leg${n}_cross"/>
      <child link="leg${n}_cylinder"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="0 1 0"/>
      <limit lower="${-pi / 3}" upper="${pi / 3}" effort="1e6" velocity="10"/>
    </joint>

    <link name="leg${n}_rod">
      <xacro:small_inertia/>
      <visual>
        <origin xyz="0 0 ${-0.3 * l0}" rpy="0 0 0"/>
        <geometry><cylinder radius="${0.6 * leg_r}" length="${0.6 * l0}"/></geometry>
        <material name="rod_silver"/>
      </visual>
    </link>
    <joint name="leg${n}_prismatic" type="prismatic">
      <parent link="leg${n}_cylinder"/>
      <child link="leg${n}_rod"/>
      <origin xyz="0 0 ${l0}" rpy="0 0 0"/>
      <axis xyz="0 0 1"/>
      <xacro:if value="${g.get('stroke')}">
        <limit lower="${min(g['stroke'][0] * su * k, g['stroke'][1] * su * k)}"
               upper="${max(g['stroke'][0] * su * k, g['stroke'][1] * su * k)}" effort="1e6" velocity="1"/>
      </xacro:if>
      <xacro:unless value="${g.get('stroke')}">
        <limit lower="${-0.5 * l0}" upper="${0.5 * l0}" effort="1e6" velocity="1"/>
      </xacro:unless>
    </joint>

    <link name="leg${n}_tip">
      <visual>
        <geometry><sphere radius="${1.4 * leg_r}"/></geometry>
        <material name="joint_orange"/>
      </visual>
    </link>
    <joint name="leg${n}_tip_joint" type="fixed">
      <parent link="leg${n}_rod"/>
      <child link="leg${n}_tip"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
    </joint>

    <link name="platform_anchor${n}"/>
    <joint name="platform_anchor${n}_joint" type="fixed">
      <parent link="platform"/>
      <child link="platform_anchor${n}"/>
      <origin xyz="${A[i][0]} ${A[i][1]} ${A[i][2]}" rpy="0 0 0"/>
    </joint>
  </xacro:macro>

  <xacro:macro name="legs" params="i">
    <xacro:if value="${i &lt; 6}">
      <xacro:leg i="${i}"/>
      <xacro:legs i="${i + 1}"/>
    </xacro:if>
  </xacro:macro>
  <xacro:legs i="0"/>
</robot>
