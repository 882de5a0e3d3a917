<!--
  Three-link planar arm: point masses m1, m2, m3 at the link tips (a small inertia I about
  each tip, which a moving body needs), massless links of lengths l1, l2, l3, hinges about
  -y (angles from the horizontal, each relative to the previous link), a motor on every joint
  and a damper b on each. An example plug-in plant of el_harness (docs/extending.md): the
  analytic twin three_link_arm.py reads every parameter back from this file.
-->
<mujoco model="three_link_arm">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="1e-3" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 -1 0" damping="0.02"/>
    <geom type="capsule" size="0.015" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <body name="link1">
      <joint name="q1"/>
      <geom fromto="0 0 0 0.6 0 0"/>
      <inertial pos="0.6 0 0" mass="1.2" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="link2" pos="0.6 0 0">
        <joint name="q2"/>
        <geom fromto="0 0 0 0.5 0 0"/>
        <inertial pos="0.5 0 0" mass="0.9" diaginertia="1e-4 1e-4 1e-4"/>
        <body name="link3" pos="0.5 0 0">
          <joint name="q3"/>
          <geom fromto="0 0 0 0.3 0 0"/>
          <inertial pos="0.3 0 0" mass="0.4" diaginertia="1e-4 1e-4 1e-4"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="u1" joint="q1" gear="1"/>
    <motor name="u2" joint="q2" gear="1"/>
    <motor name="u3" joint="q3" gear="1"/>
  </actuator>
</mujoco>
