<!-- Generated from decm_mj/params.py by `python -m decm_mj.simulation.mjcf write-scenes`: do not edit.
     The simulation's model: the vehicle and the obstacles. -->
<mujoco model="scene">
  <include file="quad2d.xml"/>

  <worldbody>
    <geom name="obstacle1" type="cylinder" pos="3.1 0 6" zaxis="0 1 0"
          size="0.6 1" rgba="0.8 0.3 0.2 1"/>
    <geom name="obstacle2" type="cylinder" pos="6.9 0 6" zaxis="0 1 0"
          size="0.6 1" rgba="0.8 0.3 0.2 1"/>
    <geom name="obstacle3" type="cylinder" pos="5 0 3" zaxis="0 1 0"
          size="0.6 1" rgba="0.8 0.3 0.2 1"/>
  </worldbody>
</mujoco>
