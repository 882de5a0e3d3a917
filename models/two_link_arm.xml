<!--
  Two-link planar arm of Xuan-Mung & Golestani (2022), paper eq. (25).

  Point masses m1, m2 at the link tips; massless links; angles measured from the horizontal,
  q2 relative to link 1. Hinge axes are 0 -1 0 so that a positive angle raises the tip
  (rotation about -y takes +x towards +z); gravity acts along -z.

  Parameters (paper, Part 1): m1 = m2 = 1 kg, l1 = l2 = 1 m, g = 9.81 m/s^2.
  The analytic twin (two_link_arm.py) reads masses, lengths, inertias and gravity back from
  the compiled model by element name, so this file is the single source of truth.
-->
<mujoco model="two_link_arm">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <option timestep="1e-3" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable" energy="enable"/>
  </option>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 -1 0" damping="0" armature="0" stiffness="0"/>
      <!-- Visual only: the links carry no mass (inertiafromgeom="false"). -->
      <geom type="capsule" size="0.02" contype="0" conaffinity="0" rgba="0.3 0.5 0.8 1"/>
      <motor ctrllimited="false"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 -3 3" dir="0 1 -1"/>
    <body name="link1" childclass="arm">
      <joint name="q1"/>
      <geom name="link1_geom" fromto="0 0 0 1 0 0"/>
      <!-- Tip mass m1 at l1 = 1 m. A moving body needs inertia above mjMINVAL (1e-15):
           1e-9 kg m^2 about every axis; the analytic model includes it. -->
      <inertial pos="1 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
      <body name="link2" pos="1 0 0">
        <joint name="q2"/>
        <geom name="link2_geom" fromto="0 0 0 1 0 0"/>
        <inertial pos="1 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
        <site name="tip" pos="1 0 0" size="0.03"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="u1" joint="q1" gear="1" class="arm"/>
    <motor name="u2" joint="q2" gear="1" class="arm"/>
  </actuator>

  <keyframe>
    <!-- Paper, Part 1: q(0) = qdot(0) = 0. -->
    <key name="home" qpos="0 0" qvel="0 0"/>
  </keyframe>
</mujoco>
