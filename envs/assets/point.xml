<!--
  Safety Gym's Point robot on a bare floor (combrl SPEC section 1).

  The body sits at the origin with identity orientation; the robot's start (x0, y0, yaw0) is written
  into qpos at reset, so one MjModel serves every instance of a task. The slide axes are therefore
  world-aligned rather than rotated by yaw0 as in the reference; with equal damping on both slides the
  dynamics are the same in exact arithmetic.

  Zones are not part of this physics model: their rules are array functions of the robot's position,
  and mocap bodies for them would cost half as much physics time again. The renderer adds them (as
  visual-only mocap cylinders) to a copy of this model.
-->
<mujoco model="combrl_point">
  <compiler angle="radian"/>
  <option timestep="0.002" integrator="Euler">
    <!-- Nothing can collide: the robot has no vertical freedom and zones are visual (SPEC section 1). -->
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="1024" offheight="1024"/>
    <quality shadowsize="0"/>
  </visual>
  <default>
    <geom condim="6" density="1" rgba="0.85 0.2 0.2 1"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <default class="zone">
      <geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" group="1"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.92 0.92 0.92" rgb2="0.86 0.86 0.86"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0 0 8.2" quat="1 0 0 0" fovy="45"/>
    <geom name="floor" type="plane" size="3.1 3.1 0.1" material="grid" rgba="1 1 1 1" contype="0" conaffinity="0"/>
    <body name="robot" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="z" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom name="robot" type="sphere" size="0.1" friction="1 0.01 0.01"/>
      <geom name="pointarrow" type="box" pos="0.1 0 0" size="0.05 0.05 0.05"/>
      <site name="robot" size="0.03"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="thrust" site="robot" gear="0.3 0 0 0 0 0"/>
    <velocity name="yaw" joint="z" gear="0.3" kv="1"/>
  </actuator>
</mujoco>
