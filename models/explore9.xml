<!-- Generated from decm_mj/params.py by `python -m decm_mj.simulation.mjcf write-scenes`: do not edit.
     Task explore9: planned start (0, 8), target (10, 8), actual start (0, 8) m; load the keyframe start to put the vehicle there. -->
<mujoco model="explore9">
  <include file="quad2d.xml"/>

  <worldbody>
    <geom name="obstacle1" type="cylinder" pos="3.1 0 6" zaxis="0 1 0"
          size="0.6 1" rgba="0.8 0.3 0.2 1"/>
    <geom name="obstacle2" type="cylinder" pos="6.9 0 6" zaxis="0 1 0"
          size="0.6 1" rgba="0.8 0.3 0.2 1"/>
    <geom name="obstacle3" type="cylinder" pos="5 0 3" zaxis="0 1 0"
          size="0.6 1" rgba="0.8 0.3 0.2 1"/>
    <site name="planned_start" pos="0 0 8" size="0.08" rgba="0.9 0.8 0.1 0.6"/>
    <site name="target" pos="10 0 8" size="0.08" rgba="0.1 0.8 0.2 0.6"/>
  </worldbody>

  <keyframe>
    <key name="start" qpos="0 8 0"/>
  </keyframe>
</mujoco>
