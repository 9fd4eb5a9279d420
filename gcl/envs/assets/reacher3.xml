<!-- gcl reacher3: a torque-controlled 3-link planar arm reaching a goal among physical obstacles
     (paper §6.1). The arm moves in the horizontal plane (hinges about z, so gravity does no work). -->
<mujoco model="gcl_reacher3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>
  <visual>
    <global offwidth="128" offheight="128"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>
    <joint type="hinge" axis="0 0 1" damping="0.05" armature="0.01"/>
    <geom contype="1" conaffinity="1" friction="0.5 0.005 0.0001" solref="0.01 1"/>
    <motor ctrllimited="true"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.75 0.75 0.75" width="64" height="64"/>
    <material name="grid" texture="grid" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0.05 0.05 1.9" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="floor" type="plane" size="1 1 0.01" material="grid" contype="0" conaffinity="0"/>
    <geom name="obstacle0" type="cylinder" pos="0.42 0.12 0.05" size="0.05 0.05" rgba="0.3 0.3 0.8 1"/>
    <geom name="obstacle1" type="cylinder" pos="0.05 0.45 0.05" size="0.05 0.05" rgba="0.3 0.3 0.8 1"/>
    <site name="goal" pos="0.35 0.4 0.05" size="0.025" rgba="0.9 0.1 0.1 1"/>
    <body name="link0" pos="0 0 0.05">
      <joint name="j0"/>
      <geom name="base" type="cylinder" size="0.04 0.03" rgba="0.2 0.2 0.2 1" contype="0" conaffinity="0"/>
      <geom name="link0" type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" rgba="0.8 0.5 0.1 1" mass="0.5"/>
      <body name="link1" pos="0.3 0 0">
        <joint name="j1" range="-2.8 2.8"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.25 0 0" size="0.018" rgba="0.8 0.6 0.1 1" mass="0.35"/>
        <body name="link2" pos="0.25 0 0">
          <joint name="j2" range="-2.8 2.8"/>
          <geom name="link2" type="capsule" fromto="0 0 0 0.2 0 0" size="0.015" rgba="0.8 0.7 0.1 1" mass="0.2"/>
          <site name="tip" pos="0.2 0 0" size="0.015" rgba="0.1 0.7 0.1 1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="link0" body2="link1"/>
    <exclude body1="link1" body2="link2"/>
  </contact>
  <actuator>
    <motor name="m0" joint="j0" ctrlrange="-4 4"/>
    <motor name="m1" joint="j1" ctrlrange="-3 3"/>
    <motor name="m2" joint="j2" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
