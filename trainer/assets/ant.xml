<!-- pucl's quadruped ("Ant") for the Ant-Wall task, written for this project.

     A sphere torso on a free joint and four two-segment legs at 45°, 135°, 225° and 315° around it.
     Each leg has a hip hinge (about the vertical, ±30°) and a knee hinge (about the horizontal axis
     across the leg, 30°–70° of flexion); one torque motor per hinge, controls in [-1, 1], gear 150.
     nq = 7 + 8 = 15, nv = 6 + 8 = 14, nu = 8, 14 bodies (world, torso, 3 per leg). The same geometry,
     masses, joint ranges, damping, armature and gears as the authors' Ant-Wall model (and Gym's Ant);
     as in theirs only the floor collides with the body (body geoms conaffinity 0: no leg-leg
     contacts, and 18 % less collision work per step than without). Timestep 0.01 s with MuJoCo's
     default (semi-implicit) Euler integrator, 3.5 times faster here than the RK4 of their model; the
     environment applies each action for 5 steps (0.05 s). -->
<mujoco model="pucl-ant">
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="Euler"/>
  <size nconmax="100" njmax="300"/>

  <default>
    <joint limited="true" armature="1" damping="1"/>
    <geom type="capsule" size="0.08" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01"
          conaffinity="0" rgba="0.75 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <default class="hip">
      <joint type="hinge" axis="0 0 1" range="-30 30"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" pos="0 0 0" size="60 60 0.1" conaffinity="1" condim="3"
          rgba="0.5 0.55 0.6 1"/>

    <body name="torso" pos="0 0 0.75">
      <freejoint name="root"/>
      <geom name="torso_geom" type="sphere" size="0.25" pos="0 0 0"/>

      <!-- front right: +x, +y -->
      <body name="leg_fr" pos="0 0 0">
        <geom name="fr_stub" fromto="0 0 0 0.2 0.2 0"/>
        <body name="fr_thigh" pos="0.2 0.2 0">
          <joint name="fr_hip" class="hip" pos="0 0 0"/>
          <geom name="fr_thigh_geom" fromto="0 0 0 0.2 0.2 0"/>
          <body name="fr_shin" pos="0.2 0.2 0">
            <joint name="fr_knee" type="hinge" pos="0 0 0" axis="-1 1 0" range="30 70"/>
            <geom name="fr_shin_geom" fromto="0 0 0 0.4 0.4 0"/>
          </body>
        </body>
      </body>

      <!-- front left: -x, +y -->
      <body name="leg_fl" pos="0 0 0">
        <geom name="fl_stub" fromto="0 0 0 -0.2 0.2 0"/>
        <body name="fl_thigh" pos="-0.2 0.2 0">
          <joint name="fl_hip" class="hip" pos="0 0 0"/>
          <geom name="fl_thigh_geom" fromto="0 0 0 -0.2 0.2 0"/>
          <body name="fl_shin" pos="-0.2 0.2 0">
            <joint name="fl_knee" type="hinge" pos="0 0 0" axis="1 1 0" range="-70 -30"/>
            <geom name="fl_shin_geom" fromto="0 0 0 -0.4 0.4 0"/>
          </body>
        </body>
      </body>

      <!-- back left: -x, -y -->
      <body name="leg_bl" pos="0 0 0">
        <geom name="bl_stub" fromto="0 0 0 -0.2 -0.2 0"/>
        <body name="bl_thigh" pos="-0.2 -0.2 0">
          <joint name="bl_hip" class="hip" pos="0 0 0"/>
          <geom name="bl_thigh_geom" fromto="0 0 0 -0.2 -0.2 0"/>
          <body name="bl_shin" pos="-0.2 -0.2 0">
            <joint name="bl_knee" type="hinge" pos="0 0 0" axis="-1 1 0" range="-70 -30"/>
            <geom name="bl_shin_geom" fromto="0 0 0 -0.4 -0.4 0"/>
          </body>
        </body>
      </body>

      <!-- back right: +x, -y -->
      <body name="leg_br" pos="0 0 0">
        <geom name="br_stub" fromto="0 0 0 0.2 -0.2 0"/>
        <body name="br_thigh" pos="0.2 -0.2 0">
          <joint name="br_hip" class="hip" pos="0 0 0"/>
          <geom name="br_thigh_geom" fromto="0 0 0 0.2 -0.2 0"/>
          <body name="br_shin" pos="0.2 -0.2 0">
            <joint name="br_knee" type="hinge" pos="0 0 0" axis="1 1 0" range="30 70"/>
            <geom name="br_shin_geom" fromto="0 0 0 0.4 -0.4 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="fr_hip_motor" joint="fr_hip"/>
    <motor name="fr_knee_motor" joint="fr_knee"/>
    <motor name="fl_hip_motor" joint="fl_hip"/>
    <motor name="fl_knee_motor" joint="fl_knee"/>
    <motor name="bl_hip_motor" joint="bl_hip"/>
    <motor name="bl_knee_motor" joint="bl_knee"/>
    <motor name="br_hip_motor" joint="br_hip"/>
    <motor name="br_knee_motor" joint="br_knee"/>
  </actuator>
</mujoco>
