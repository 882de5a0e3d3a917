<!--
  Mass on a car with an inclined ramp, paper eq. (26) (the funnel-control benchmark of
  Berger, Le and Reis 2018).

  A car of mass m1 slides on x, pushed by the force u; a mass m2 slides along a ramp fixed
  to the car and inclined by alpha, coordinate s, held by a spring k and a damper d.

      [[m1 + m2, m2 cos a], [m2 cos a, m2]] [x'', s''] + [0, k s + d s'] = [u, 0]

  Eq. (26) has no gravity term, so gravity is off here (the ramp is inclined in a plane
  without gravity). Parameters (the literature's values; the paper's Part 3 text is cut off):
  m1 = 4 kg, m2 = 1 kg, k = 2 N/m, d = 1 N s/m, alpha = pi/4.
  The ramp axis is (cos alpha, 0, sin alpha) = (0.70710678118654757, 0, 0.70710678118654757).
  The analytic twin (mass_on_car.py) reads m1, m2, k, d and alpha (from the joint axes) back
  from the compiled model by element name.
-->
<mujoco model="mass_on_car">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <option timestep="1e-3" integrator="RK4" gravity="0 0 0">
    <flag contact="disable" energy="enable"/>
  </option>

  <default>
    <default class="car">
      <joint type="slide" damping="0" armature="0" stiffness="0" springref="0"/>
      <geom contype="0" conaffinity="0"/>
      <motor ctrllimited="false"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 -3 3" dir="0 1 -1"/>
    <body name="car" childclass="car">
      <joint name="x" axis="1 0 0"/>
      <geom name="car_geom" type="box" size="0.3 0.15 0.05" rgba="0.3 0.5 0.8 1"/>
      <!-- Slides do not rotate: the rotational inertia only has to exceed mjMINVAL. -->
      <inertial pos="0 0 0" mass="4" diaginertia="1e-9 1e-9 1e-9"/>
      <body name="mass">
        <!-- Spring k = 2 N/m (joint stiffness, rest at s = 0) and damper d = 1 N s/m
             act in qfrc_passive. Note: the Euler integrator treats this damping implicitly. -->
        <joint name="s" axis="0.70710678118654757 0 0.70710678118654757" stiffness="2" damping="1"/>
        <geom name="mass_geom" type="sphere" size="0.05" rgba="0.8 0.4 0.3 1"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="u" joint="x" gear="1" class="car"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0" qvel="0 0"/>
  </keyframe>
</mujoco>
