<mujoco model="iioct_probe">
  <!-- iiOCT probe (seed 000): one OCT fibre in a thin probe. Attach at a robot's tool_mount
       site: the body frame is the mount frame, +z the tool axis. The tip site lies on the tool
       axis and its +z is the beam direction (frame "tip" of DESIGN.md). Numbers: README.md. -->
  <compiler angle="radian"/>
  <default>
    <default class="iioct_probe">
      <geom type="cylinder" contype="0" conaffinity="0" group="3" rgba="0.85 0.85 0.9 1"/>
      <site group="4" size="0.0002" rgba="0.1 0.6 1 1"/>
    </default>
  </default>
  <worldbody>
    <body name="probe" childclass="iioct_probe" gravcomp="1">
      <inertial pos="0 0 0.008" mass="0.003" diaginertia="7e-8 7e-8 4e-9"/>
      <geom name="hub" size="0.0015 0.004" pos="0 0 0.004"/>
      <geom name="shaft" size="0.00025 0.0135" pos="0 0 0.0215"/>
      <site name="tip" pos="0 0 0.035"/>
    </body>
  </worldbody>
</mujoco>
