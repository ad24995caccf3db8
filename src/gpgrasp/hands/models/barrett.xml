<!--
  Barrett BH8-282 hand, written for gpgrasp from Barrett's published finger kinematics
  (BH8-280/282 D-H table: Aw = 25 mm, A1 = 50 mm, A2 = 70 mm, A3 = 50 mm, D3 = 9.5 mm,
  Dw = 76 mm, fixed distal bend 42 deg; joint ranges: spread 180 deg, proximal 140 deg,
  distal 48 deg, distal driven at 1/3 of the proximal angle).

  Frame of the root body "palm" = gpgrasp's palm frame: origin at the centre of the palm plate
  surface (79 mm above the wrist flange), z out of the palm towards where the fingers close,
  y towards finger 3, x from finger 1 towards finger 2. The flexion axes lie 3 mm below the
  palm surface (76 mm above the flange). Every finger body has x along the link (outwards at
  the zero pose), z on the side the finger closes to, and flexes about -y.

  Couplings (equality constraints, and the same ones in barrett.toml for the kinematics):
  f2_spread = spread (the two fingers turn by the same angle in opposite senses about the palm
  normal), fN_dist = fN_prox / 3. Collision geometry: boxes and a cylinder sized to the links.
  Masses add up to the BH8-282's 0.98 kg.
  Finger links are gravity-compensated (gravcomp): the hand's worm drives hold them.
-->
<mujoco model="barrett">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast"/>

  <default>
    <default class="barrett">
      <joint damping="0.05" armature="0.005" frictionloss="0.001"/>
      <geom type="box" friction="1 0.005 0.0001" condim="4" solref="0.004 1"/>
      <position kp="5" kv="0.2" forcerange="-2 2"/>
      <site group="4" rgba="0.9 0.3 0.2 0.3"/>
      <default class="flex">
        <joint axis="0 -1 0" range="0 2.44"/>
        <position ctrlrange="0 2.44"/>
      </default>
      <default class="distal">
        <joint axis="0 -1 0" range="0 0.84"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="bh_palm" rgba="0.25 0.27 0.30 1"/>
    <material name="bh_knuckle" rgba="0.55 0.57 0.60 1"/>
    <material name="bh_proximal" rgba="0.72 0.74 0.76 1"/>
    <material name="bh_distal" rgba="0.85 0.86 0.87 1"/>
  </asset>

  <worldbody>
    <body name="palm" childclass="barrett">
      <geom name="palm_base" type="cylinder" size="0.0445 0.0395" pos="0 0 -0.0395"
            mass="0.52" material="bh_palm"/>
      <!-- fixed knuckle fork of finger 3 -->
      <geom name="palm_f3_fork" size="0.0123 0.0097 0.024" pos="0 0.0553 -0.013"
            mass="0.03" material="bh_knuckle"/>
      <site name="palm_centre" size="0.005" type="sphere"/>

      <!-- finger 1: knuckle on the spread axis at x = -Aw, turning clockwise about z -->
      <body name="f1_knuckle" pos="-0.025 0 -0.003" quat="0.70710678 0 0 -0.70710678" gravcomp="1">
        <joint name="spread" axis="0 0 -1" range="0 3.14159265"/>
        <geom name="f1_knuckle_fork" size="0.0185 0.0123 0.0242" pos="0.0465 0 -0.0098"
              mass="0.05" material="bh_knuckle"/>
        <body name="f1_proximal" pos="0.05 0 0" gravcomp="1">
          <joint name="f1_prox" class="flex"/>
          <geom name="f1_proximal_link" size="0.031 0.0105 0.0135" pos="0.037 0 0.001"
                mass="0.065" material="bh_proximal"/>
          <body name="f1_distal" pos="0.07 0 0" quat="0.93358043 0 -0.35836795 0" gravcomp="1">
            <joint name="f1_dist" class="distal"/>
            <geom name="f1_distal_link" size="0.022 0.0115 0.00825" pos="0.030 0 0.00125"
                  mass="0.045" material="bh_distal"/>
            <site name="f1_tip" pos="0.048 0 0.0095" size="0.002" type="sphere"/>
            <site name="f1_pad" pos="0.030 0 0.0095" size="0.026 0.0135 0.004" type="box"/>
          </body>
        </body>
      </body>

      <!-- finger 2: knuckle at x = +Aw, turning counter-clockwise about z -->
      <body name="f2_knuckle" pos="0.025 0 -0.003" quat="0.70710678 0 0 -0.70710678" gravcomp="1">
        <joint name="f2_spread" axis="0 0 1" range="0 3.14159265"/>
        <geom name="f2_knuckle_fork" size="0.0185 0.0123 0.0242" pos="0.0465 0 -0.0098"
              mass="0.05" material="bh_knuckle"/>
        <body name="f2_proximal" pos="0.05 0 0" gravcomp="1">
          <joint name="f2_prox" class="flex"/>
          <geom name="f2_proximal_link" size="0.031 0.0105 0.0135" pos="0.037 0 0.001"
                mass="0.065" material="bh_proximal"/>
          <body name="f2_distal" pos="0.07 0 0" quat="0.93358043 0 -0.35836795 0" gravcomp="1">
            <joint name="f2_dist" class="distal"/>
            <geom name="f2_distal_link" size="0.022 0.0115 0.00825" pos="0.030 0 0.00125"
                  mass="0.045" material="bh_distal"/>
            <site name="f2_tip" pos="0.048 0 0.0095" size="0.002" type="sphere"/>
            <site name="f2_pad" pos="0.030 0 0.0095" size="0.026 0.0135 0.004" type="box"/>
          </body>
        </body>
      </body>

      <!-- finger 3: fixed to the palm at y = +A1, pointing along +y -->
      <body name="f3_proximal" pos="0 0.05 -0.003" quat="0.70710678 0 0 0.70710678" gravcomp="1">
        <joint name="f3_prox" class="flex"/>
        <geom name="f3_proximal_link" size="0.031 0.0105 0.0135" pos="0.037 0 0.001"
              mass="0.065" material="bh_proximal"/>
        <body name="f3_distal" pos="0.07 0 0" quat="0.93358043 0 -0.35836795 0" gravcomp="1">
          <joint name="f3_dist" class="distal"/>
          <geom name="f3_distal_link" size="0.022 0.0115 0.00825" pos="0.030 0 0.00125"
                mass="0.045" material="bh_distal"/>
          <site name="f3_tip" pos="0.048 0 0.0095" size="0.002" type="sphere"/>
          <site name="f3_pad" pos="0.030 0 0.0095" size="0.026 0.0135 0.004" type="box"/>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- adjacent links (the palm is static, so MuJoCo's parent filter does not cover it) -->
    <exclude body1="palm" body2="f1_knuckle"/>
    <exclude body1="palm" body2="f2_knuckle"/>
    <exclude body1="palm" body2="f3_proximal"/>
    <!-- the proximal links turn inside their knuckle forks: no contact with the palm there -->
    <exclude body1="palm" body2="f1_proximal"/>
    <exclude body1="palm" body2="f2_proximal"/>
  </contact>

  <equality>
    <joint name="spread_coupling" joint1="f2_spread" joint2="spread" polycoef="0 1 0 0 0"/>
    <joint name="f1_distal_coupling" joint1="f1_dist" joint2="f1_prox" polycoef="0 0.33333333 0 0 0"/>
    <joint name="f2_distal_coupling" joint1="f2_dist" joint2="f2_prox" polycoef="0 0.33333333 0 0 0"/>
    <joint name="f3_distal_coupling" joint1="f3_dist" joint2="f3_prox" polycoef="0 0.33333333 0 0 0"/>
  </equality>

  <actuator>
    <position name="spread" joint="spread" class="barrett" ctrlrange="0 3.14159265"/>
    <position name="f1_prox" joint="f1_prox" class="flex"/>
    <position name="f2_prox" joint="f2_prox" class="flex"/>
    <position name="f3_prox" joint="f3_prox" class="flex"/>
  </actuator>

  <sensor>
    <touch name="f1_touch" site="f1_pad"/>
    <touch name="f2_touch" site="f2_pad"/>
    <touch name="f3_touch" site="f3_pad"/>
  </sensor>
</mujoco>
