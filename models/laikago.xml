<!--
  Unitree Laikago for mjx_loco, built from primitive geoms.
  Numbers: ../shared/reference/FACTS.md section 3 (pybullet_data URDF kinematics
  and masses, unitree_ros inertias). Joint convention: Unitree SDK style, zero =
  leg straight down, hip (thigh) positive swings the knee backwards, knee negative
  folds the foot forwards; standing pose abd 0, hip 0.67, knee -1.25 rad.
  Joint order (qpos[7:], actuators): FR, FL, RR, RL x (abduction, hip, knee).

  Collision classes (contype / conaffinity): robot geoms have contype 1 and
  conaffinity 0, so they touch the terrain (conaffinity 1) and movable obstacles
  but never each other. The foot spheres always collide; the shin capsules
  ("shin" class) are switched on or off by mjx_loco.robot.build_model
  (PhysicsConfig.shin_collision). The trunk has no collision geom: a trunk
  touching the ground ends the episode and is detected against the heightfield
  in JAX (mjx_loco.robot.trunk_ground_clearance). Visual geoms are group 1.

  This file holds the robot only; mjx_loco.robot.build_model adds the terrain
  heightfield (sized from GridConfig), solver options and, for evaluation, the
  obstacle pool.
-->
<mujoco model="laikago">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001"/>

  <visual>
    <global offwidth="1280" offheight="720"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.42 0.38" rgb2="0.55 0.52 0.47" width="256" height="256"/>
    <material name="terrain" texture="grid" texrepeat="24 24" reflectance="0.05"/>
    <material name="body" rgba="0.85 0.85 0.82 1"/>
    <material name="dark" rgba="0.15 0.15 0.17 1"/>
    <material name="foot" rgba="0.1 0.1 0.1 1"/>
  </asset>

  <default>
    <joint damping="0" armature="0.005" frictionloss="0"/>
    <geom contype="0" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
    <default class="abduction">
      <joint axis="1 0 0" range="-0.872665 1.047198"/>
    </default>
    <default class="hip">
      <joint axis="0 1 0" range="-0.523599 3.926991"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="-2.775074 -0.610865"/>
    </default>
    <default class="visual">
      <geom group="1" contype="0" conaffinity="0" density="0"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.0265" contype="1" conaffinity="0" group="3" density="0" material="foot"/>
    </default>
    <default class="shin">
      <geom type="capsule" size="0.018" contype="1" conaffinity="0" group="3" density="0" rgba="0.3 0.3 0.8 0.4"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0.2 0.3 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <body name="trunk" pos="0 0 0.45">
      <freejoint name="root"/>
      <inertial pos="0.0023 0 0.0252" mass="13.733" fullinertia="0.07335 0.25068 0.25447 0 0 0"/>
      <geom name="trunk_visual" class="visual" type="box" size="0.2808 0.086 0.09375" material="body"/>
      <geom class="visual" type="box" size="0.06 0.05 0.03" pos="0.25 0 0.07" material="dark"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="lidar" pos="0.22 0 0.13" size="0.02"/>
      <body name="FR_hip" pos="0.2191 -0.0875 0">
        <inertial pos="0 0 0" mass="1.096" diaginertia="0.000822 0.000983 0.000865"/>
        <joint name="FR_abduction" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.03" pos="0 -0.010 0" zaxis="1 0 0" material="dark"/>
        <body name="FR_thigh" pos="0 -0.0370 0">
          <inertial pos="0 -0.020 -0.032" mass="1.528" diaginertia="0.00992 0.00928 0.00178"/>
          <joint name="FR_hip" class="hip"/>
          <geom class="visual" type="cylinder" size="0.045 0.025" zaxis="0 1 0" material="dark"/>
          <geom class="visual" type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25" material="body"/>
          <body name="FR_calf" pos="0 0 -0.25">
            <inertial pos="-0.0022 0 -0.123" mass="0.241" diaginertia="0.00618 0.00620 0.0000348"/>
            <joint name="FR_knee" class="knee"/>
            <geom name="FR_shin" class="shin" fromto="0 0 -0.02 0 0 -0.2" />
            <geom class="visual" type="capsule" size="0.014" fromto="0 0 0 0 0 -0.235" material="dark"/>
            <body name="FR_toe" pos="0 0 -0.25">
              <inertial pos="0 0 0" mass="0.06" diaginertia="1.7e-5 1.7e-5 1.7e-5"/>
              <geom name="FR_foot" class="foot"/>
              <site name="FR_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.2191 0.0875 0">
        <inertial pos="0 0 0" mass="1.096" diaginertia="0.000822 0.000983 0.000865"/>
        <joint name="FL_abduction" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.03" pos="0 0.010 0" zaxis="1 0 0" material="dark"/>
        <body name="FL_thigh" pos="0 0.0370 0">
          <inertial pos="0 0.020 -0.032" mass="1.528" diaginertia="0.00992 0.00928 0.00178"/>
          <joint name="FL_hip" class="hip"/>
          <geom class="visual" type="cylinder" size="0.045 0.025" zaxis="0 1 0" material="dark"/>
          <geom class="visual" type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25" material="body"/>
          <body name="FL_calf" pos="0 0 -0.25">
            <inertial pos="-0.0022 0 -0.123" mass="0.241" diaginertia="0.00618 0.00620 0.0000348"/>
            <joint name="FL_knee" class="knee"/>
            <geom name="FL_shin" class="shin" fromto="0 0 -0.02 0 0 -0.2" />
            <geom class="visual" type="capsule" size="0.014" fromto="0 0 0 0 0 -0.235" material="dark"/>
            <body name="FL_toe" pos="0 0 -0.25">
              <inertial pos="0 0 0" mass="0.06" diaginertia="1.7e-5 1.7e-5 1.7e-5"/>
              <geom name="FL_foot" class="foot"/>
              <site name="FL_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.2191 -0.0875 0">
        <inertial pos="0 0 0" mass="1.096" diaginertia="0.000822 0.000983 0.000865"/>
        <joint name="RR_abduction" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.03" pos="0 -0.010 0" zaxis="1 0 0" material="dark"/>
        <body name="RR_thigh" pos="0 -0.0370 0">
          <inertial pos="0 -0.020 -0.032" mass="1.528" diaginertia="0.00992 0.00928 0.00178"/>
          <joint name="RR_hip" class="hip"/>
          <geom class="visual" type="cylinder" size="0.045 0.025" zaxis="0 1 0" material="dark"/>
          <geom class="visual" type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25" material="body"/>
          <body name="RR_calf" pos="0 0 -0.25">
            <inertial pos="-0.0022 0 -0.123" mass="0.241" diaginertia="0.00618 0.00620 0.0000348"/>
            <joint name="RR_knee" class="knee"/>
            <geom name="RR_shin" class="shin" fromto="0 0 -0.02 0 0 -0.2" />
            <geom class="visual" type="capsule" size="0.014" fromto="0 0 0 0 0 -0.235" material="dark"/>
            <body name="RR_toe" pos="0 0 -0.25">
              <inertial pos="0 0 0" mass="0.06" diaginertia="1.7e-5 1.7e-5 1.7e-5"/>
              <geom name="RR_foot" class="foot"/>
              <site name="RR_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.2191 0.0875 0">
        <inertial pos="0 0 0" mass="1.096" diaginertia="0.000822 0.000983 0.000865"/>
        <joint name="RL_abduction" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.03" pos="0 0.010 0" zaxis="1 0 0" material="dark"/>
        <body name="RL_thigh" pos="0 0.0370 0">
          <inertial pos="0 0.020 -0.032" mass="1.528" diaginertia="0.00992 0.00928 0.00178"/>
          <joint name="RL_hip" class="hip"/>
          <geom class="visual" type="cylinder" size="0.045 0.025" zaxis="0 1 0" material="dark"/>
          <geom class="visual" type="capsule" size="0.022" fromto="0 0 0 0 0 -0.25" material="body"/>
          <body name="RL_calf" pos="0 0 -0.25">
            <inertial pos="-0.0022 0 -0.123" mass="0.241" diaginertia="0.00618 0.00620 0.0000348"/>
            <joint name="RL_knee" class="knee"/>
            <geom name="RL_shin" class="shin" fromto="0 0 -0.02 0 0 -0.2" />
            <geom class="visual" type="capsule" size="0.014" fromto="0 0 0 0 0 -0.235" material="dark"/>
            <body name="RL_toe" pos="0 0 -0.25">
              <inertial pos="0 0 0" mass="0.06" diaginertia="1.7e-5 1.7e-5 1.7e-5"/>
              <geom name="RL_foot" class="foot"/>
              <site name="RL_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_abduction" joint="FR_abduction" ctrlrange="-18.95 18.95"/>
    <motor name="FR_hip" joint="FR_hip" ctrlrange="-40 40"/>
    <motor name="FR_knee" joint="FR_knee" ctrlrange="-40 40"/>
    <motor name="FL_abduction" joint="FL_abduction" ctrlrange="-18.95 18.95"/>
    <motor name="FL_hip" joint="FL_hip" ctrlrange="-40 40"/>
    <motor name="FL_knee" joint="FL_knee" ctrlrange="-40 40"/>
    <motor name="RR_abduction" joint="RR_abduction" ctrlrange="-18.95 18.95"/>
    <motor name="RR_hip" joint="RR_hip" ctrlrange="-40 40"/>
    <motor name="RR_knee" joint="RR_knee" ctrlrange="-40 40"/>
    <motor name="RL_abduction" joint="RL_abduction" ctrlrange="-18.95 18.95"/>
    <motor name="RL_hip" joint="RL_hip" ctrlrange="-40 40"/>
    <motor name="RL_knee" joint="RL_knee" ctrlrange="-40 40"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <framequat name="orientation" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
