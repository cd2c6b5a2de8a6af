<mujoco model="rcm4dof">
  <!-- 4-DoF eye-surgery manipulator with a remote centre of motion (RCM), GEYEDANCE-like
       (seed 000): pitch and yaw about axes meeting at the RCM, insertion along the tool axis,
       roll about the tool axis. The base frame origin IS the RCM point and base +z is the
       nominal tool direction (into the eye). A kinematically equivalent serial chain: the
       hardware RCM mechanism is not modelled. Numbers and their origin: README.md. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="rcm4dof">
      <geom type="box" contype="0" conaffinity="0" group="4" rgba="0.78 0.8 0.85 1"/>
      <site group="4" size="0.002" rgba="1 0.3 0.1 1"/>
      <default class="rcm_hinge">
        <joint type="hinge" limited="true" armature="0.01" damping="0"/>
        <position kp="1000" dampratio="1" ctrllimited="true"/>
      </default>
      <default class="rcm_slide">
        <joint type="slide" limited="true" armature="0.5" damping="0"/>
        <position kp="6e4" dampratio="1" ctrllimited="true"/>
      </default>
      <default class="rcm_roll">
        <joint type="hinge" limited="true" armature="0.002" damping="0"/>
        <position kp="200" dampratio="1" ctrllimited="true"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="rcm4dof">
      <site name="rcm" size="0.001"/>
      <geom name="housing" size="0.04 0.015 0.02" pos="0 -0.06 -0.12" rgba="0.3 0.3 0.33 1"/>
      <body name="pitch_link" gravcomp="1">
        <inertial pos="0 0 -0.09" mass="0.3" diaginertia="2e-4 2e-4 1e-4"/>
        <joint name="rcm_pitch" class="rcm_hinge" axis="1 0 0" range="-0.52359878 0.52359878"/>
        <geom name="pitch_arc" size="0.01 0.04 0.01" pos="0 -0.03 -0.10"/>
        <body name="yaw_link" gravcomp="1">
          <inertial pos="0 0 -0.075" mass="0.2" diaginertia="1e-4 1e-4 5e-5"/>
          <joint name="rcm_yaw" class="rcm_hinge" axis="0 1 0" range="-0.52359878 0.52359878"/>
          <geom name="yaw_arc" size="0.03 0.008 0.008" pos="0 0 -0.085"/>
          <body name="carriage" gravcomp="1">
            <inertial pos="0 0 -0.055" mass="0.1" diaginertia="3e-5 3e-5 1e-5"/>
            <joint name="insertion" class="rcm_slide" axis="0 0 1" range="0 0.03"/>
            <geom name="carriage_block" size="0.008 0.008 0.01" pos="0 0 -0.055"/>
            <body name="roll_link" pos="0 0 -0.04" gravcomp="1">
              <inertial pos="0 0 -0.005" mass="0.03" diaginertia="2e-6 2e-6 1e-6"/>
              <joint name="roll" class="rcm_roll" axis="0 0 1" range="-3.14159265 3.14159265"/>
              <geom name="roll_collar" type="cylinder" size="0.004 0.005" pos="0 0 -0.005"/>
              <!-- +z of tool_mount is the tool axis; it lies on the base z line through the RCM -->
              <site name="tool_mount"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="rcm_pitch" joint="rcm_pitch" class="rcm_hinge" ctrlrange="-0.52359878 0.52359878"/>
    <position name="rcm_yaw" joint="rcm_yaw" class="rcm_hinge" ctrlrange="-0.52359878 0.52359878"/>
    <position name="insertion" joint="insertion" class="rcm_slide" ctrlrange="0 0.03"/>
    <position name="roll" joint="roll" class="rcm_roll" ctrlrange="-3.14159265 3.14159265"/>
  </actuator>
</mujoco>
