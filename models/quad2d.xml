<!--
  Planar quadrotor of the DE-CCM reference setup (docs/run-contract.md: parameters and conventions):
  the vehicle alone. The scenes beside it include this file: scene.xml (the vehicle and the
  obstacles, what the simulation compiles) and one scene per task (task1.xml, ..., explore9.xml:
  the obstacles, the task's start and target markers and a keyframe "start" at its actual
  start), generated from decm_mj/params.py by `python -m decm_mj.simulation.mjcf write-scenes`.
  Open any of them with `python -m mujoco.viewer --mjcf=models/task1.xml`.

  Conventions (binding, checked by decm_mj.simulation.mjcf.validate_model on the scene):
  * slide joints px (axis +x) and pz (axis +z), hinge phi with axis 0 -1 0 so that qpos[2]
    equals the paper's phi (positive phi turns body x toward world +z);
  * motors u1, u2: general actuators with unit gain and no bias (a <motor>), site
    transmission, force along body z, ctrl in N equal to the paper's u1, u2; u1 sits at
    body +x, so its thrust makes phidot' positive; ctrlrange [0, 1.5 m g] is a last guard
    only (the controller enforces U); dyntype none (ideal thrust) here; a motor time
    constant (decm_mj.simulation.mjcf.compile_model motor_tau > 0) turns them into a
    first-order thrust lag, dyntype filterexact with actearly true;
  * body quad: mass 0.486 kg, inertia J = 0.00383 kg m^2 about y (the mass matrix is
    diag(m, m, J)); collision box quad_frame spanning the rotor arms
    (half-sizes = decm_mj.params.VEHICLE: 0.25 along x, 0.05 along y, 0.03 along z);
  * obstacle1..3 (in the scenes, not here): cylinders with axis along y at
    decm_mj.params.OBSTACLES, long enough along y that the box-to-cylinder distance equals
    the planar rectangle-to-circle one;
  * no floor, gravity -9.81 along z, Euler integrator (RK4 would call the control
    callback four times per step), timestep replaced by sim_dt at load time.
  The propeller disturbance is applied by the control callback through xfrc_applied.
-->
<mujoco model="quad2d">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="0.0002" gravity="0 0 -9.81" integrator="Euler"
          ccd_tolerance="1e-12" ccd_iterations="200"/>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <worldbody>
    <light name="sun" pos="5 -20 20" dir="0 1 -1" directional="true"/>
    <camera name="side" pos="5 -22 5" xyaxes="1 0 0 0 0 1" fovy="45"/>

    <body name="quad" pos="0 0 0">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="pz" type="slide" axis="0 0 1"/>
      <joint name="phi" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" mass="0.486" diaginertia="0.002 0.00383 0.002"/>
      <geom name="quad_frame" type="box" size="0.25 0.05 0.03" rgba="0.2 0.3 0.8 1"/>
      <site name="rotor1" pos="0.25 0 0" size="0.02"/>
      <site name="rotor2" pos="-0.25 0 0" size="0.02"/>
    </body>
  </worldbody>

  <actuator>
    <general name="u1" site="rotor1" gear="0 0 1 0 0 0" ctrlrange="0 7.151490"
             dyntype="none" gaintype="fixed" gainprm="1" biastype="none"/>
    <general name="u2" site="rotor2" gear="0 0 1 0 0 0" ctrlrange="0 7.151490"
             dyntype="none" gaintype="fixed" gainprm="1" biastype="none"/>
  </actuator>
</mujoco>
