<!--
  coman_arm: a CoMan-like right arm (4 DOF) on a fixed torso, for learning torque primitives.

  Source and assumptions. The kinematic layout follows the CoMan humanoid arm of the
  Italian Institute of Technology (Tsagarakis et al., "CoMan: a compliant humanoid", and the
  compact model of Colasanto, Tsagarakis and Caldwell, BioRob 2012, ref. [24] of Petric et al.):
  shoulder flexion/extension (pitch), abduction/adduction (roll), humeral rotation (yaw), elbow
  flexion. Published figures are partial, so the numbers below are rounded assumptions in that range:
    - upper arm (shoulder centre to elbow axis) 0.20 m; forearm incl. hand (elbow to palm) 0.20 m;
    - masses: shoulder pitch/roll housings 0.5 + 0.4 kg, upper arm (with yaw and elbow drives)
      1.4 kg, forearm + hand 1.2 kg (total moving mass 3.5 kg), inertias of solid cylinders;
    - peak joint torques (harmonic drives behind series elastic elements): shoulder pitch and roll
      55 N m, shoulder yaw 25 N m, elbow 35 N m; these are the motors' ctrlrange;
    - reflected rotor inertia (armature) 0.02 kg m^2, viscous damping 0.3-0.5 N m s/rad and
      Coulomb friction (frictionloss) 0.5-0.8 N m per joint: the SEA drives of CoMan are known for
      noticeable friction, and the controller has no friction or gravity model, so the torque
      primitive must absorb both.
  Frames. The torso body sits at the world origin, unrotated, and is the base frame (x forward,
  y left, z up). The right shoulder centre is at (0, -0.18, 0). At q = 0 the arm hangs down (-z).
  Joint signs: +pitch raises the arm forward, +roll abducts it outward (-y), +yaw turns the
  forearm inward (about the upper-arm axis), +elbow flexes the forearm forward/up.
  Contacts: all geoms have contype = conaffinity = 0 on purpose (no self- or torso-collisions).
  Timestep 1 ms: the impedance runs as an explicit Python control law once per step, and 1 ms
  (the rate of CoMan's joint controllers) keeps the stiff preset well inside explicit stability.
-->
<mujoco model="coman_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1"/>
    <joint armature="0.02" limited="true"/>
    <site size="0.012" rgba="1 0.2 0.2 1"/>
  </default>

  <worldbody>
    <light name="top" pos="0 0 1.5" dir="0 0 -1"/>
    <body name="torso" pos="0 0 0">
      <geom name="torso" type="box" size="0.06 0.12 0.17" pos="-0.05 0 -0.15" rgba="0.3 0.3 0.35 1"/>
      <geom name="neck" type="cylinder" size="0.04 0.04" pos="-0.05 0 0.06" rgba="0.3 0.3 0.35 1"/>
      <site name="base" pos="0 0 0" size="0.01" rgba="0.2 0.2 1 1"/>
      <body name="r_shoulder_pitch_link" pos="0 -0.18 0">
        <joint name="r_shoulder_pitch" axis="0 -1 0" range="-1.0 2.8" damping="0.5" frictionloss="0.8"/>
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.0006 0.0006 0.0006"/>
        <geom type="cylinder" size="0.045 0.035" quat="0.7071068 0.7071068 0 0"/>
        <body name="r_shoulder_roll_link" pos="0 0 0">
          <joint name="r_shoulder_roll" axis="-1 0 0" range="-0.5 2.0" damping="0.5" frictionloss="0.8"/>
          <inertial pos="0 0 -0.02" mass="0.4" diaginertia="0.0004 0.0004 0.0003"/>
          <geom type="cylinder" size="0.04 0.03" quat="0.7071068 0 0.7071068 0"/>
          <body name="r_upper_arm" pos="0 0 0">
            <joint name="r_shoulder_yaw" axis="0 0 1" range="-1.5 1.5" damping="0.3" frictionloss="0.5"/>
            <!-- solid cylinder r = 0.04 m, l = 0.2 m, 1.4 kg -->
            <inertial pos="0 0 -0.1" mass="1.4" diaginertia="0.0052 0.0052 0.0011"/>
            <geom type="capsule" fromto="0 0 -0.03 0 0 -0.18" size="0.035"/>
            <body name="r_forearm" pos="0 0 -0.2">
              <joint name="r_elbow" axis="0 -1 0" range="0.0 2.4" damping="0.3" frictionloss="0.5"/>
              <!-- forearm + hand lumped: CoM 0.11 m from the elbow, 1.2 kg -->
              <inertial pos="0 0 -0.11" mass="1.2" diaginertia="0.0045 0.0045 0.0008"/>
              <geom type="cylinder" size="0.035 0.03" quat="0.7071068 0.7071068 0 0"/>
              <geom type="capsule" fromto="0 0 -0.02 0 0 -0.16" size="0.03"/>
              <geom name="hand" type="box" size="0.03 0.012 0.04" pos="0 0 -0.19" rgba="0.85 0.7 0.6 1"/>
              <site name="ee" pos="0 0 -0.2"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="r_shoulder_pitch" joint="r_shoulder_pitch" ctrlrange="-55 55"/>
    <motor name="r_shoulder_roll" joint="r_shoulder_roll" ctrlrange="-55 55"/>
    <motor name="r_shoulder_yaw" joint="r_shoulder_yaw" ctrlrange="-25 25"/>
    <motor name="r_elbow" joint="r_elbow" ctrlrange="-35 35"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.1 0.5 0.8 1.7"/>
  </keyframe>
</mujoco>
