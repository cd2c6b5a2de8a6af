<mujoco model="needle">
  <!-- Subretinal injection needle (seed 001): 80 um outer diameter, mounted OFF the
       end-effector axis by a lateral arm, parallel to it. Attach at a robot's tool_mount site:
       the body frame is the mount frame, +z the tool axis. The tip site sits at the needle end,
       its +z along the needle (frame "tip" of DESIGN.md). Numbers: README.md. -->
  <compiler angle="radian"/>
  <default>
    <default class="needle">
      <geom contype="0" conaffinity="0" group="3" rgba="0.8 0.8 0.82 1"/>
      <site group="4" size="0.0002" rgba="0.1 0.6 1 1"/>
    </default>
  </default>
  <worldbody>
    <body name="needle" childclass="needle" gravcomp="1">
      <inertial pos="0.0025 0 0.004" mass="0.004" diaginertia="1.5e-7 1.5e-7 1e-7"/>
      <geom name="hub" type="cylinder" size="0.002 0.003" pos="0 0 0.003"/>
      <geom name="arm" type="box" size="0.003 0.001 0.001" pos="0.003 0 0.005"/>
      <geom name="ferrule" type="cylinder" size="0.0004 0.002" pos="0.005 0 0.008"/>
      <geom name="shaft" type="cylinder" size="0.00004 0.01" pos="0.005 0 0.020"/>
      <site name="tip" pos="0.005 0 0.030"/>
    </body>
  </worldbody>
</mujoco>
