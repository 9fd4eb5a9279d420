<!-- gcl peg7: a torque-controlled 7-DoF arm (yaw, pitch, roll, elbow pitch, roll, wrist pitch, roll)
     holding a peg (welded: part of the last link) above a block with a 0.1 m deep square hole
     (paper §6.1). The hole body is moved per condition. Only the peg and the block collide. -->
<mujoco model="gcl_peg7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <global offwidth="128" offheight="128"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>
    <joint damping="0.5" armature="0.05"/>
    <geom contype="0" conaffinity="0" density="600" rgba="0.7 0.7 0.75 1"/>
    <default class="block">
      <geom type="box" contype="1" conaffinity="1" rgba="0.55 0.4 0.25 1" friction="0.3 0.005 0.0001"/>
    </default>
    <motor ctrllimited="true"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.7 0.7 0.7" width="64" height="64"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0.3 0 2" dir="0 0 -1" directional="true"/>
    <camera name="side" pos="0.3 -1.3 0.6" xyaxes="1 0 0 0 0.327 0.945" fovy="45"/>
    <geom name="floor" type="plane" pos="0 0 -0.12" size="1.5 1.5 0.01" material="grid"/>
    <body name="hole" pos="0.45 0 0">
      <geom name="wall_px" class="block" pos="0.071 0 -0.05" size="0.049 0.12 0.05"/>
      <geom name="wall_nx" class="block" pos="-0.071 0 -0.05" size="0.049 0.12 0.05"/>
      <geom name="wall_py" class="block" pos="0 0.071 -0.05" size="0.022 0.049 0.05"/>
      <geom name="wall_ny" class="block" pos="0 -0.071 -0.05" size="0.022 0.049 0.05"/>
      <geom name="hole_floor" class="block" pos="0 0 -0.11" size="0.12 0.12 0.01"/>
      <site name="hole_bottom" pos="0 0 -0.1" size="0.01" rgba="0.9 0.1 0.1 1"/>
      <site name="hole_top" pos="0 0 0" size="0.005" rgba="0.1 0.9 0.1 0"/>
    </body>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" fromto="0 0 -0.12 0 0 0.22" size="0.05" rgba="0.3 0.3 0.3 1"/>
      <body name="yaw" pos="0 0 0.3">
        <joint name="j0" type="hinge" axis="0 0 1" range="-1.6 1.6"/>
        <geom type="sphere" size="0.05" rgba="0.3 0.3 0.3 1"/>
        <body name="shoulder">
          <joint name="j1" type="hinge" axis="0 1 0" range="-1.5 1.8"/>
          <inertial pos="0 0 0" mass="0.05" diaginertia="1e-4 1e-4 1e-4"/>
          <body name="upper_arm">
            <joint name="j2" type="hinge" axis="1 0 0" range="-3.1 3.1"/>
            <geom type="capsule" fromto="0 0 0 0.35 0 0" size="0.03"/>
            <body name="elbow" pos="0.35 0 0">
              <joint name="j3" type="hinge" axis="0 1 0" range="-2.6 2.6"/>
              <inertial pos="0 0 0" mass="0.05" diaginertia="1e-4 1e-4 1e-4"/>
              <body name="forearm">
                <joint name="j4" type="hinge" axis="1 0 0" range="-3.1 3.1"/>
                <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.025"/>
                <body name="wrist" pos="0.3 0 0">
                  <joint name="j5" type="hinge" axis="0 1 0" range="-2.6 2.6"/>
                  <inertial pos="0 0 0" mass="0.05" diaginertia="1e-4 1e-4 1e-4"/>
                  <body name="hand">
                    <joint name="j6" type="hinge" axis="1 0 0" range="-3.1 3.1"/>
                    <geom type="capsule" fromto="0 0 0 0.06 0 0" size="0.02" rgba="0.3 0.3 0.3 1"/>
                    <geom name="peg" type="cylinder" fromto="0.06 0 0 0.16 0 0" size="0.012"
                          contype="1" conaffinity="1" rgba="0.2 0.4 0.9 1" friction="0.3 0.005 0.0001"/>
                    <site name="peg_top" pos="0.06 0 0" size="0.006" rgba="0.9 0.9 0.1 1"/>
                    <site name="peg_tip" pos="0.16 0 0" size="0.006" rgba="0.9 0.9 0.1 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m0" joint="j0" ctrlrange="-30 30"/>
    <motor name="m1" joint="j1" ctrlrange="-30 30"/>
    <motor name="m2" joint="j2" ctrlrange="-15 15"/>
    <motor name="m3" joint="j3" ctrlrange="-15 15"/>
    <motor name="m4" joint="j4" ctrlrange="-6 6"/>
    <motor name="m5" joint="j5" ctrlrange="-6 6"/>
    <motor name="m6" joint="j6" ctrlrange="-3 3"/>
  </actuator>
</mujoco>
