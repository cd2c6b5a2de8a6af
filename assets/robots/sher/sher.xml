<mujoco model="sher">
  <!-- Steady-Hand Eye Robot (seed 001, section II-A): X, Y, Z translation stages at the base,
       then roll and tilt of the tool. Model only; scene.xml adds floor and light.
       Every number and its origin is listed in README.md. SI units (m, kg, s, rad). -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="sher">
      <geom type="box" contype="0" conaffinity="0" group="4" rgba="0.75 0.75 0.78 1"/>
      <site group="4" size="0.002" rgba="1 0.3 0.1 1"/>
      <default class="stage">
        <joint type="slide" limited="true" armature="1.0" damping="0"/>
        <position kp="2e5" dampratio="1" ctrllimited="true"/>
      </default>
      <default class="rotary">
        <joint type="hinge" limited="true" armature="0.005" damping="0"/>
        <position kp="500" dampratio="1" ctrllimited="true"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="sher">
      <geom name="base_plate" size="0.10 0.10 0.01" pos="0 0 0.01" rgba="0.3 0.3 0.33 1"/>
      <body name="x_stage" pos="0 0 0.03" gravcomp="1">
        <inertial pos="0 0 0" mass="0.6" diaginertia="7.3e-4 7.3e-4 1.44e-3"/>
        <joint name="x" class="stage" axis="1 0 0" range="-0.025 0.025"/>
        <geom name="x_carriage" size="0.06 0.06 0.008"/>
        <body name="y_stage" pos="0 0 0.02" gravcomp="1">
          <inertial pos="0 0 0" mass="0.5" diaginertia="4.3e-4 4.3e-4 8.3e-4"/>
          <joint name="y" class="stage" axis="0 1 0" range="-0.025 0.025"/>
          <geom name="y_carriage" size="0.05 0.05 0.008"/>
          <body name="z_stage" pos="0 0 0.02" gravcomp="1">
            <inertial pos="0 0.03 0.11" mass="0.4" diaginertia="1.2e-3 1.0e-3 4e-4"/>
            <joint name="z" class="stage" axis="0 0 1" range="-0.025 0.025"/>
            <geom name="z_column" size="0.02 0.02 0.08" pos="0 0 0.08"/>
            <geom name="z_arm" size="0.015 0.06 0.01" pos="0 0.06 0.15"/>
            <body name="roll_link" pos="0 0.12 0.14" gravcomp="1">
              <inertial pos="0 0 0" mass="0.15" diaginertia="1.67e-5 1.67e-5 1.08e-5"/>
              <joint name="roll" class="rotary" axis="0 0 1" range="-3.14159265 3.14159265"/>
              <geom name="roll_housing" type="cylinder" size="0.012 0.015"/>
              <body name="tilt_link" pos="0 0 -0.02" gravcomp="1">
                <inertial pos="0 0 -0.025" mass="0.1" diaginertia="2.1e-5 2.1e-5 1.8e-6"/>
                <joint name="tilt" class="rotary" axis="1 0 0" range="-0.52359878 0.52359878"/>
                <geom name="tool_holder" type="capsule" size="0.006" fromto="0 0 0 0 0 -0.05"/>
                <!-- +z of tool_mount is the tool axis, pointing down (world -z) at home -->
                <site name="tool_mount" pos="0 0 -0.06" quat="0 1 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="x" joint="x" class="stage" ctrlrange="-0.025 0.025"/>
    <position name="y" joint="y" class="stage" ctrlrange="-0.025 0.025"/>
    <position name="z" joint="z" class="stage" ctrlrange="-0.025 0.025"/>
    <position name="roll" joint="roll" class="rotary" ctrlrange="-3.14159265 3.14159265"/>
    <position name="tilt" joint="tilt" class="rotary" ctrlrange="-0.52359878 0.52359878"/>
  </actuator>
</mujoco>
