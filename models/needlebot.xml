<!--
  needlebot: 4-DOF parallel biopsy-needle robot (SPEC section 2). SI units (m, kg, s, rad).

  Two blocks, b (lower, pivot at the world origin) and a (upper, pivot at z = d), each on an
  x-carriage (slide along x on the frame) carrying a y-slide. Each of the four axes has a motor
  rotor (hinge, armature = rotor inertia) coupled to its slide by a lead screw, x = lead * beta / 2pi,
  as a stiff joint equality. The motor driver is a position servo on the rotor angle with a torque
  limit and a first-order lag. The needle hangs in a gimbal at block b's pivot (two hinges) and
  slides through a sleeve that is tied to block a's pivot by a ball (connect) constraint.

  Every number here is the documented default of needlebot.plant.PlantParams / Geometry (see
  docs/plant.md); needlebot.plant.Plant rewrites them from its parameters before compiling, so this
  file also loads on its own.  Axis order everywhere: (x_a, y_a, x_b, y_b).
  Visual geometry only: every geom has contype = conaffinity = 0 and contacts are disabled.
  After compiling, Plant also sets each slide's dof_invweight0 to include the rotor inertia
  reflected through its screw (stiffer friction and end stops; see docs/plant.md).
-->
<mujoco model="needlebot">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false" meshdir="meshes"/>

  <!-- Euler, not implicitfast: implicit handling of the servo's kv after the constraint solve
       makes the screw equality slip during hard accelerations; explicit kv is stable here
       (kv * dt / J = 0.18). -->
  <option timestep="0.001" integrator="Euler" solver="Newton" iterations="30"
          tolerance="1e-10" gravity="0 0 -9.81">
    <flag contact="disable" energy="disable"/>
  </option>

  <visual>
    <quality shadowsize="1024"/>
    <global offwidth="1280" offheight="960" azimuth="130" elevation="-28"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="20"/>
    <scale framelength="0.05" framewidth="0.003"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.86 0.9 0.95" rgb2="0.32 0.38 0.46"
             width="256" height="256"/>
    <!-- plain floor: a textured one costs a quarter of the frame time on a software renderer -->
    <material name="floor" rgba="0.42 0.45 0.5 1" specular="0" shininess="0" reflectance="0"/>
    <material name="alu" rgba="0.72 0.74 0.77 1" specular="0.6" shininess="0.6"/>
    <material name="frame" rgba="0.45 0.48 0.52 1" specular="0.4" shininess="0.4"/>
    <material name="steel" rgba="0.82 0.83 0.85 1" specular="1" shininess="0.9"/>
    <material name="thread" rgba="0.62 0.6 0.55 1" specular="0.8" shininess="0.7"/>
    <material name="motor" rgba="0.12 0.12 0.14 1" specular="0.5" shininess="0.5"/>
    <material name="block_a" rgba="0.15 0.42 0.85 1" specular="0.5" shininess="0.5"/>
    <material name="block_b" rgba="0.9 0.45 0.1 1" specular="0.5" shininess="0.5"/>
    <material name="carriage" rgba="0.55 0.57 0.6 1" specular="0.5" shininess="0.5"/>
    <material name="marker" rgba="0.95 0.8 0.1 1"/>
    <material name="tip" rgba="0.9 0.05 0.05 1" emission="0.4"/>
    <material name="hub" rgba="0.1 0.65 0.35 1"/>
    <mesh name="thread_x" file="thread_x.stl"/>
    <mesh name="thread_y" file="thread_y.stl"/>
    <mesh name="gimbal_ring" file="gimbal_ring.stl"/>
    <mesh name="socket_ring" file="socket_ring.stl"/>
    <mesh name="needle_tip" file="needle_tip.stl"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0" group="0"/>
    <site group="0"/>
    <!-- Carriage slides: viscous damping (N s/m), Coulomb friction (N), hard stops at +-travel. -->
    <default class="slide">
      <joint type="slide" limited="true" range="-0.02 0.02" damping="2" frictionloss="3"
             solreflimit="0.002 1" solimplimit="0.99 0.9999 0.0001"
             solreffriction="0.002 1" solimpfriction="0.9999 0.9999 0.001"/>
    </default>
    <!-- Motor rotors (with screw): armature = rotor inertia (kg m^2), damping (N m s/rad). -->
    <default class="rotor">
      <joint type="hinge" armature="1e-06" damping="2e-06"/>
    </default>
    <!-- Passive needle joints: a little damping keeps the linkage quiet. -->
    <default class="needle">
      <joint damping="1e-05" armature="0"/>
    </default>
    <default class="screw">
      <equality solref="0.002 1" solimp="0.9999 0.9999 0.001"/>
    </default>
    <default class="servo">
      <position kp="0.016" kv="0.00018" timeconst="0.005" forcelimited="true"
                forcerange="-0.2 0.2"/>
    </default>
    <default class="rail">
      <geom type="box" material="steel"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.35 -0.45 0.9" dir="-0.35 0.45 -0.9" directional="true"
           castshadow="true" diffuse="0.75 0.75 0.75" specular="0.3 0.3 0.3"/>
    <light name="fill" pos="-0.5 0.4 0.6" dir="0.5 -0.4 -0.6" directional="true"
           castshadow="false" diffuse="0.3 0.3 0.32" specular="0 0 0"/>
    <geom name="floor" type="plane" pos="0 0 -0.065" size="0.8 0.8 0.1" material="floor"/>

    <!-- robot (the default, first camera): 3/4 view from above framing the whole robot, both
         blocks, the four lead screws and the needle through both pivots. -->
    <camera name="robot" pos="0.1195 -0.2563 0.3371"
            xyaxes="0.9063 0.4226 0 -0.3237 0.6943 0.6428" fovy="45"/>
    <!-- overview: 3/4 view from above of the whole robot; closeup: from below block b, the
         needle, its tip and both blocks; front: level view along +y; needle: the tip workspace. -->
    <camera name="overview" pos="0.25 -0.34 0.38"
            xyaxes="0.8057 0.5924 0 -0.4032 0.5483 0.7327" fovy="45"/>
    <camera name="closeup" pos="0.075 -0.09 -0.02"
            xyaxes="0.7682 0.6402 0 0.0652 -0.0783 0.9948" fovy="45"/>
    <camera name="front" pos="0 -0.6 0.02" xyaxes="1 0 0 0 0.0333 0.9994" fovy="40"/>
    <!-- needle: level side view (along +y) at the tip's height, framing the tip workspace -->
    <camera name="needle" pos="0 -0.16 -0.035" xyaxes="1 0 0 0 0.0187 0.9998" fovy="50"/>

    <!-- Frame (outer 0.376 x 0.376 x 0.16 m): four posts and two square rings. -->
    <geom name="post_pp" type="box" pos="0.178 0.178 0.015" size="0.0098 0.0098 0.08" material="frame"/>
    <geom name="post_pm" type="box" pos="0.178 -0.178 0.015" size="0.0098 0.0098 0.08" material="frame"/>
    <geom name="post_mp" type="box" pos="-0.178 0.178 0.015" size="0.0098 0.0098 0.08" material="frame"/>
    <geom name="post_mm" type="box" pos="-0.178 -0.178 0.015" size="0.0098 0.0098 0.08" material="frame"/>
    <geom name="top_xp" type="box" pos="0 0.178 0.085" size="0.188 0.01 0.01" material="frame"/>
    <geom name="top_xm" type="box" pos="0 -0.178 0.085" size="0.188 0.01 0.01" material="frame"/>
    <geom name="top_yp" type="box" pos="0.178 0 0.085" size="0.01 0.168 0.01" material="frame"/>
    <geom name="top_ym" type="box" pos="-0.178 0 0.085" size="0.01 0.168 0.01" material="frame"/>
    <geom name="bot_xp" type="box" pos="0 0.178 -0.055" size="0.188 0.01 0.01" material="frame"/>
    <geom name="bot_xm" type="box" pos="0 -0.178 -0.055" size="0.188 0.01 0.01" material="frame"/>
    <geom name="bot_yp" type="box" pos="0.178 0 -0.055" size="0.01 0.168 0.01" material="frame"/>
    <geom name="bot_ym" type="box" pos="-0.178 0 -0.055" size="0.01 0.168 0.01" material="frame"/>

    <!-- ============================ block b stack (z = 0) ============================ -->
    <body name="base_b" pos="0 0 0">
      <geom name="rail_b_p" class="rail" pos="0 0.16 -0.009" size="0.168 0.008 0.004"/>
      <geom name="rail_b_m" class="rail" pos="0 -0.16 -0.009" size="0.168 0.008 0.004"/>
      <geom name="beam_b_m" type="box" pos="-0.164 0 -0.009" size="0.004 0.152 0.004" material="frame"/>
      <geom name="beam_b_p" type="box" pos="0.164 0 -0.009" size="0.004 0.152 0.004" material="frame"/>
      <geom name="motor_can_x_b" type="cylinder" fromto="-0.162 0.125 0 -0.128 0.125 0"
            size="0.012" material="motor"/>
      <geom name="flange_x_b" type="box" pos="-0.127 0.125 -0.002" size="0.002 0.014 0.011" material="alu"/>
      <geom name="bearing_x_b" type="box" pos="0.124 0.125 -0.002" size="0.004 0.01 0.009" material="alu"/>
      <body name="rotor_x_b" pos="0 0.125 0">
        <inertial pos="0 0 0" mass="0.02" diaginertia="1e-10 1e-10 1e-10"/>
        <joint name="rotor_x_b" class="rotor" axis="1 0 0"/>
        <geom type="mesh" mesh="thread_x" euler="0 1.5708 0" material="thread"/>
        <geom type="cylinder" fromto="-0.126 0 0 -0.12 0 0" size="0.007" material="steel"/>
        <geom type="box" pos="-0.123 0 0.006" size="0.0032 0.002 0.002" material="marker"/>
      </body>
      <body name="carriage_b" pos="0 0 0">
        <inertial pos="0 0 0" mass="0.15" diaginertia="1e-4 1e-4 1e-4"/>
        <joint name="slide_x_b" class="slide" axis="1 0 0"/>
        <geom type="box" pos="0.02 0 0" size="0.006 0.148 0.005" material="carriage"/>
        <geom type="box" pos="-0.02 0 0" size="0.006 0.148 0.005" material="carriage"/>
        <geom type="box" pos="0 0.155 -0.002" size="0.03 0.012 0.006" material="alu"/>
        <geom type="box" pos="0 -0.155 -0.002" size="0.03 0.012 0.006" material="alu"/>
        <geom type="box" pos="0 0.125 0" size="0.026 0.01 0.007" material="alu"/>
        <geom name="motor_can_y_b" type="cylinder" fromto="0.034 -0.142 0.009 0.034 -0.108 0.009"
              size="0.009" material="motor"/>
        <geom type="box" pos="0.034 -0.107 0.009" size="0.011 0.002 0.009" material="alu"/>
        <geom type="box" pos="0.034 0.093 0.009" size="0.007 0.003 0.007" material="alu"/>
        <body name="rotor_y_b" pos="0.034 0 0.009">
          <inertial pos="0 0 0" mass="0.02" diaginertia="1e-10 1e-10 1e-10"/>
          <joint name="rotor_y_b" class="rotor" axis="0 1 0"/>
          <geom type="mesh" mesh="thread_y" euler="-1.5708 0 0" material="thread"/>
          <geom type="cylinder" fromto="0 -0.105 0 0 -0.095 0" size="0.006" material="steel"/>
          <geom type="box" pos="0 -0.1 0.005" size="0.002 0.004 0.0018" material="marker"/>
        </body>
        <body name="block_b" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.06" diaginertia="1e-5 1e-5 1e-5"/>
          <joint name="slide_y_b" class="slide" axis="0 1 0"/>
          <geom type="box" pos="0.0115 0 0" size="0.0025 0.018 0.007" material="block_b"/>
          <geom type="box" pos="-0.0115 0 0" size="0.0025 0.018 0.007" material="block_b"/>
          <geom type="box" pos="0 0.0135 0" size="0.009 0.0045 0.007" material="block_b"/>
          <geom type="box" pos="0 -0.0135 0" size="0.009 0.0045 0.007" material="block_b"/>
          <geom type="box" pos="0.027 0 0.009" size="0.013 0.007 0.005" material="block_b"/>
          <site name="pivot_b" pos="0 0 0" size="0.001"/>
          <body name="gimbal_b" pos="0 0 0">
            <inertial pos="0 0 0" mass="0.001" diaginertia="1e-8 1e-8 1e-8"/>
            <joint name="gimbal_x" class="needle" type="hinge" axis="1 0 0"/>
            <geom type="mesh" mesh="gimbal_ring" material="steel"/>
            <geom type="cylinder" fromto="0.0085 0 0 0.0092 0 0" size="0.0012" material="steel"/>
            <geom type="cylinder" fromto="-0.0085 0 0 -0.0092 0 0" size="0.0012" material="steel"/>
            <body name="needle" pos="0 0 0">
              <inertial pos="0 0 0.01" mass="0.004" diaginertia="5e-6 5e-6 1e-9"/>
              <joint name="gimbal_y" class="needle" type="hinge" axis="0 1 0"/>
              <geom name="needle_collar" type="cylinder" fromto="0 0 -0.003 0 0 0.003" size="0.0032"
                    material="steel"/>
              <geom type="cylinder" fromto="0 0.0032 0 0 0.0065 0" size="0.001" material="steel"/>
              <geom type="cylinder" fromto="0 -0.0032 0 0 -0.0065 0" size="0.001" material="steel"/>
              <geom name="needle_shaft" type="cylinder" fromto="0 0 -0.045 0 0 0.07" size="0.0006"
                    material="steel"/>
              <geom name="needle_tip" type="mesh" mesh="needle_tip" pos="0 0 -0.0475" material="steel"/>
              <geom name="needle_hub" type="cylinder" fromto="0 0 0.07 0 0 0.082" size="0.0028"
                    material="hub"/>
              <site name="tip" pos="0 0 -0.05" size="0.0012" material="tip"/>
              <body name="sleeve" pos="0 0 0.03">
                <inertial pos="0 0 0" mass="0.002" diaginertia="1e-8 1e-8 1e-8"/>
                <joint name="sleeve_slide" class="needle" type="slide" axis="0 0 1"/>
                <geom name="sleeve_ball" type="sphere" size="0.0042" material="steel"/>
                <site name="sleeve_pivot" pos="0 0 0" size="0.001"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- ============================ block a stack (z = d) ============================ -->
    <body name="base_a" pos="0 0 0.03">
      <geom name="rail_a_p" class="rail" pos="0 0.16 -0.009" size="0.168 0.008 0.004"/>
      <geom name="rail_a_m" class="rail" pos="0 -0.16 -0.009" size="0.168 0.008 0.004"/>
      <geom name="beam_a_m" type="box" pos="-0.164 0 -0.009" size="0.004 0.152 0.004" material="frame"/>
      <geom name="beam_a_p" type="box" pos="0.164 0 -0.009" size="0.004 0.152 0.004" material="frame"/>
      <geom name="motor_can_x_a" type="cylinder" fromto="0.128 -0.125 0 0.162 -0.125 0"
            size="0.012" material="motor"/>
      <geom name="flange_x_a" type="box" pos="0.127 -0.125 -0.002" size="0.002 0.014 0.011" material="alu"/>
      <geom name="bearing_x_a" type="box" pos="-0.124 -0.125 -0.002" size="0.004 0.01 0.009" material="alu"/>
      <body name="rotor_x_a" pos="0 -0.125 0">
        <inertial pos="0 0 0" mass="0.02" diaginertia="1e-10 1e-10 1e-10"/>
        <joint name="rotor_x_a" class="rotor" axis="1 0 0"/>
        <geom type="mesh" mesh="thread_x" euler="0 1.5708 0" material="thread"/>
        <geom type="cylinder" fromto="0.12 0 0 0.126 0 0" size="0.007" material="steel"/>
        <geom type="box" pos="0.123 0 0.006" size="0.0032 0.002 0.002" material="marker"/>
      </body>
      <body name="carriage_a" pos="0 0 0">
        <inertial pos="0 0 0" mass="0.15" diaginertia="1e-4 1e-4 1e-4"/>
        <joint name="slide_x_a" class="slide" axis="1 0 0"/>
        <geom type="box" pos="0.02 0 0" size="0.006 0.148 0.005" material="carriage"/>
        <geom type="box" pos="-0.02 0 0" size="0.006 0.148 0.005" material="carriage"/>
        <geom type="box" pos="0 0.155 -0.002" size="0.03 0.012 0.006" material="alu"/>
        <geom type="box" pos="0 -0.155 -0.002" size="0.03 0.012 0.006" material="alu"/>
        <geom type="box" pos="0 -0.125 0" size="0.026 0.01 0.007" material="alu"/>
        <geom name="motor_can_y_a" type="cylinder" fromto="-0.034 0.108 0.009 -0.034 0.142 0.009"
              size="0.009" material="motor"/>
        <geom type="box" pos="-0.034 0.107 0.009" size="0.011 0.002 0.009" material="alu"/>
        <geom type="box" pos="-0.034 -0.093 0.009" size="0.007 0.003 0.007" material="alu"/>
        <body name="rotor_y_a" pos="-0.034 0 0.009">
          <inertial pos="0 0 0" mass="0.02" diaginertia="1e-10 1e-10 1e-10"/>
          <joint name="rotor_y_a" class="rotor" axis="0 1 0"/>
          <geom type="mesh" mesh="thread_y" euler="-1.5708 0 0" material="thread"/>
          <geom type="cylinder" fromto="0 0.095 0 0 0.105 0" size="0.006" material="steel"/>
          <geom type="box" pos="0 0.1 0.005" size="0.002 0.004 0.0018" material="marker"/>
        </body>
        <body name="block_a" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
          <joint name="slide_y_a" class="slide" axis="0 1 0"/>
          <geom type="box" pos="0.0115 0 0" size="0.0025 0.018 0.007" material="block_a"/>
          <geom type="box" pos="-0.0115 0 0" size="0.0025 0.018 0.007" material="block_a"/>
          <geom type="box" pos="0 0.0135 0" size="0.009 0.0045 0.007" material="block_a"/>
          <geom type="box" pos="0 -0.0135 0" size="0.009 0.0045 0.007" material="block_a"/>
          <geom type="box" pos="-0.027 0 0.009" size="0.013 0.007 0.005" material="block_a"/>
          <geom type="mesh" mesh="socket_ring" material="steel"/>
          <site name="pivot_a" pos="0 0 0" size="0.001"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- Lead screws: rotor = (2pi / lead) * slide, polycoef = "0 2pi/lead 0 0 0" (lead 0.002 m).
         The rotor is joint1 on purpose: MuJoCo's regulariser of a joint equality scales with the
         sum of both joints' inverse weights, which the light rotor dominates; writing the
         residual in rotor radians makes the coupling 1/k^2 = 1e7 times stiffer in slide terms
         than slide = k * rotor would be (that form slips ~0.4 mm under the servo's torque). -->
    <joint name="screw_x_a" class="screw" joint1="rotor_x_a" joint2="slide_x_a"
           polycoef="0 3141.592653589793 0 0 0"/>
    <joint name="screw_y_a" class="screw" joint1="rotor_y_a" joint2="slide_y_a"
           polycoef="0 3141.592653589793 0 0 0"/>
    <joint name="screw_x_b" class="screw" joint1="rotor_x_b" joint2="slide_x_b"
           polycoef="0 3141.592653589793 0 0 0"/>
    <joint name="screw_y_b" class="screw" joint1="rotor_y_b" joint2="slide_y_b"
           polycoef="0 3141.592653589793 0 0 0"/>
    <!-- Needle sleeve held in block a's ball socket (free rotation, no translation). -->
    <connect name="sleeve_socket" class="screw" site1="sleeve_pivot" site2="pivot_a"/>
  </equality>

  <actuator>
    <!-- Motor drivers: position servo on the rotor angle (rad), torque limit (N m), lag (s). -->
    <position name="motor_x_a" class="servo" joint="rotor_x_a"/>
    <position name="motor_y_a" class="servo" joint="rotor_y_a"/>
    <position name="motor_x_b" class="servo" joint="rotor_x_b"/>
    <position name="motor_y_b" class="servo" joint="rotor_y_b"/>
  </actuator>

  <sensor>
    <jointpos name="encoder_x_a" joint="slide_x_a"/>
    <jointpos name="encoder_y_a" joint="slide_y_a"/>
    <jointpos name="encoder_x_b" joint="slide_x_b"/>
    <jointpos name="encoder_y_b" joint="slide_y_b"/>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
    <actuatorfrc name="torque_x_a" actuator="motor_x_a"/>
    <actuatorfrc name="torque_y_a" actuator="motor_y_a"/>
    <actuatorfrc name="torque_x_b" actuator="motor_x_b"/>
    <actuatorfrc name="torque_y_b" actuator="motor_y_b"/>
  </sensor>
</mujoco>
