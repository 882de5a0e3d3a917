<!--
  Single pendulum: a point mass m on a massless rod of length l, hinged at the origin, the
  angle q measured from the horizontal (positive raises the tip), a motor on the hinge and a
  viscous damper b. An example plug-in plant of el_harness (docs/extending.md): the analytic
  twin pendulum.py reads m, l, I, g and b back from this file.
-->
<mujoco model="pendulum">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="1e-3" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="rod">
      <joint name="q" type="hinge" axis="0 -1 0" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.01" contype="0" conaffinity="0"/>
      <inertial pos="0.5 0 0" mass="0.8" diaginertia="1e-4 1e-4 1e-4"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="u" joint="q" gear="1"/>
  </actuator>
</mujoco>
