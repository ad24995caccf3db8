<!--
  LEAP Hand (Shaw, Agarwal, Pathak, RSS 2023), right hand, written for gpgrasp from the published
  kinematics of the hand's URDF (github.com/leap-hand/LEAP_Hand_Sim, assets/leap_hand/robot.urdf):
  the joint origins and axes, the joint limits and the link masses. Per finger (index, middle,
  ring, 45.45 mm apart) the MCP forward joint comes first and the MCP side (abduction) joint
  turns with it, 38.1 mm out along the finger; then 15 mm to the PIP, 36.1 mm to the DIP and
  48 mm to the end of the fingertip. The thumb turns across the palm (joint 12), rolls about its
  own axis (13), and flexes at two joints 17 mm and 63.6 mm further out (14, 15), 60 mm from
  its tip. The fingertip ends are the published "tip_head" frames (0, -0.048, 0.015) and
  (0, -0.06, -0.015) of the fingertip links (github.com/leap-hand LEAP URDF with tip heads,
  as redistributed in whats-lab/dexterous-hand-urdf leap_hand/leap_hand_right.urdf).

  Frame of the root body "palm" = gpgrasp's palm frame: origin on the palm's front face, under
  the middle finger's abduction axis, 42.9 mm behind the MCP forward axes; z out of the palm (the side the fingers close to), x towards the fingertips, y
  from the index towards the ring finger. This is the published palm link ("palm_lower")
  turned half a turn about its x axis and moved by (-0.05, -0.03689, -0.0345) m in it.
  Every finger body has z along the link and flexes about +y, closing towards its +x side (the
  pad side); the thumb's bodies likewise along the thumb (its zero pose points it straight out
  of the index side of the palm, in the palm's plane, as the published model does).

  Joint numbers of the real hand: index 0-3, middle 4-7, ring 8-11 (each: MCP side, MCP
  forward, PIP, DIP), thumb 12-15; gpgrasp's actuated order (leap.toml) is thumb, index,
  middle, ring. Collision geometry: boxes sized to the links (20 mm thick, 24 mm wide around
  the Dynamixel XC330 motors), a rounded 10 mm radius end on each fingertip. Total mass 0.74 kg.
  Finger links are gravity-compensated (gravcomp), standing in for the stiff position servos.
-->
<mujoco model="leap">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast"/>

  <default>
    <default class="leap">
      <joint axis="0 1 0" damping="0.03" armature="0.001" frictionloss="0.001"/>
      <geom type="box" friction="1 0.005 0.0001" condim="4" solref="0.004 1"/>
      <position kp="3" kv="0.06" forcerange="-0.95 0.95"/>
      <site group="4" rgba="0.9 0.3 0.2 0.3"/>
      <default class="side">
        <joint axis="1 0 0" range="-1.047 1.047"/>
        <position ctrlrange="-1.047 1.047"/>
      </default>
      <default class="mcp">
        <joint range="-0.314 2.23"/>
        <position ctrlrange="-0.314 2.23"/>
      </default>
      <default class="pip">
        <joint range="-0.506 1.885"/>
        <position ctrlrange="-0.506 1.885"/>
      </default>
      <default class="dip">
        <joint range="-0.366 2.042"/>
        <position ctrlrange="-0.366 2.042"/>
      </default>
      <default class="thumb_swing">
        <joint axis="-1 0 0" range="-0.349 2.094"/>
        <position ctrlrange="-0.349 2.094"/>
      </default>
      <default class="thumb_roll">
        <joint axis="0 0 1" range="-0.47 2.443"/>
        <position ctrlrange="-0.47 2.443"/>
      </default>
      <default class="thumb_mcp">
        <joint range="-1.2 1.9"/>
        <position ctrlrange="-1.2 1.9"/>
      </default>
      <default class="thumb_ip">
        <joint range="-1.34 1.88"/>
        <position ctrlrange="-1.34 1.88"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="lp_palm" rgba="0.20 0.20 0.22 1"/>
    <material name="lp_motor" rgba="0.12 0.12 0.13 1"/>
    <material name="lp_link" rgba="0.87 0.87 0.20 1"/>
    <material name="lp_tip" rgba="0.95 0.95 0.93 1"/>
  </asset>

  <worldbody>
    <body name="palm" childclass="leap">
      <!-- under the fingers, the full width; the heel leaves the index side to the thumb -->
      <geom name="palm_front" size="0.021 0.058 0.023" pos="0.009 0 -0.023" mass="0.16" material="lp_palm"/>
      <geom name="palm_heel" size="0.019 0.0325 0.023" pos="-0.031 0.0175 -0.023" mass="0.077" material="lp_palm"/>
      <site name="palm_centre" size="0.005" type="sphere"/>
      <!-- thumb: on the index side of the heel, pointing out of the palm's side at zero -->
      <body name="thumb_base" pos="-0.0324 -0.03565 -0.01288" quat="0.70710678 0.70710678 0 0" gravcomp="1">
        <joint name="thumb_swing" class="thumb_swing"/>
        <geom name="thumb_base_link" size="0.011 0.012 0.012" pos="0 0 0.004" mass="0.032" material="lp_motor"/>
        <body name="thumb_proximal" pos="0 0 0.0143" gravcomp="1">
          <joint name="thumb_roll" class="thumb_roll"/>
          <geom name="thumb_proximal_link" size="0.009 0.011 0.0085" pos="0 0 0.0085" mass="0.003" material="lp_link"/>
          <body name="thumb_medial" pos="0 0 0.017" gravcomp="1">
            <joint name="thumb_mcp" class="thumb_mcp"/>
            <geom name="thumb_medial_link" size="0.01 0.012 0.0213" pos="0 0 0.0233" mass="0.038" material="lp_motor"/>
            <body name="thumb_distal" pos="0 0 0.0466" gravcomp="1">
              <joint name="thumb_ip" class="thumb_ip"/>
              <geom name="thumb_distal_link" size="0.01 0.012 0.021" pos="0 0 0.023" mass="0.039" material="lp_motor"/>
              <geom name="thumb_fingertip" type="capsule" size="0.01 0.006" pos="0 0 0.044" mass="0.01" material="lp_tip"/>
              <site name="thumb_tip" pos="0.01 0 0.045" size="0.002" type="sphere"/>
              <site name="thumb_end" pos="0 0 0.06" size="0.002" type="sphere"/>
              <site name="thumb_pad" type="capsule" size="0.016 0.012" pos="0 0 0.044"/>
            </body>
          </body>
        </body>
      </body>
      <!-- index finger -->
      <body name="index_base" pos="0.0429 -0.04545 -0.01578" quat="0 0.70710678 0 0.70710678" gravcomp="1">
        <joint name="index_mcp" class="mcp"/>
        <geom name="index_base_link" size="0.01 0.012 0.019" pos="0 0 0.019" mass="0.044" material="lp_motor"/>
        <body name="index_proximal" pos="0.0008 0 0.0381" gravcomp="1">
          <joint name="index_side" class="side"/>
          <geom name="index_proximal_link" size="0.01 0.012 0.0105" pos="0 0 0.0095" mass="0.032" material="lp_link"/>
          <body name="index_medial" pos="0 0 0.015" gravcomp="1">
            <joint name="index_pip" class="pip"/>
            <geom name="index_medial_link" size="0.01 0.012 0.0165" pos="0 0 0.0185" mass="0.037" material="lp_motor"/>
            <body name="index_distal" pos="0 0 0.0361" gravcomp="1">
              <joint name="index_dip" class="dip"/>
              <geom name="index_distal_link" size="0.01 0.012 0.015" pos="0 0 0.017" mass="0.008" material="lp_link"/>
              <geom name="index_fingertip" type="capsule" size="0.01 0.005" pos="0 0 0.033" mass="0.008" material="lp_tip"/>
              <site name="index_tip" pos="0.01 0 0.034" size="0.002" type="sphere"/>
              <site name="index_end" pos="0 0 0.048" size="0.002" type="sphere"/>
              <site name="index_pad" type="capsule" size="0.016 0.01" pos="0 0 0.032"/>
            </body>
          </body>
        </body>
      </body>
      <!-- middle finger -->
      <body name="middle_base" pos="0.0429 0 -0.01578" quat="0 0.70710678 0 0.70710678" gravcomp="1">
        <joint name="middle_mcp" class="mcp"/>
        <geom name="middle_base_link" size="0.01 0.012 0.019" pos="0 0 0.019" mass="0.044" material="lp_motor"/>
        <body name="middle_proximal" pos="0.0008 0 0.0381" gravcomp="1">
          <joint name="middle_side" class="side"/>
          <geom name="middle_proximal_link" size="0.01 0.012 0.0105" pos="0 0 0.0095" mass="0.032" material="lp_link"/>
          <body name="middle_medial" pos="0 0 0.015" gravcomp="1">
            <joint name="middle_pip" class="pip"/>
            <geom name="middle_medial_link" size="0.01 0.012 0.0165" pos="0 0 0.0185" mass="0.037" material="lp_motor"/>
            <body name="middle_distal" pos="0 0 0.0361" gravcomp="1">
              <joint name="middle_dip" class="dip"/>
              <geom name="middle_distal_link" size="0.01 0.012 0.015" pos="0 0 0.017" mass="0.008" material="lp_link"/>
              <geom name="middle_fingertip" type="capsule" size="0.01 0.005" pos="0 0 0.033" mass="0.008" material="lp_tip"/>
              <site name="middle_tip" pos="0.01 0 0.034" size="0.002" type="sphere"/>
              <site name="middle_end" pos="0 0 0.048" size="0.002" type="sphere"/>
              <site name="middle_pad" type="capsule" size="0.016 0.01" pos="0 0 0.032"/>
            </body>
          </body>
        </body>
      </body>
      <!-- ring finger -->
      <body name="ring_base" pos="0.0429 0.04545 -0.01578" quat="0 0.70710678 0 0.70710678" gravcomp="1">
        <joint name="ring_mcp" class="mcp"/>
        <geom name="ring_base_link" size="0.01 0.012 0.019" pos="0 0 0.019" mass="0.044" material="lp_motor"/>
        <body name="ring_proximal" pos="0.0008 0 0.0381" gravcomp="1">
          <joint name="ring_side" class="side"/>
          <geom name="ring_proximal_link" size="0.01 0.012 0.0105" pos="0 0 0.0095" mass="0.032" material="lp_link"/>
          <body name="ring_medial" pos="0 0 0.015" gravcomp="1">
            <joint name="ring_pip" class="pip"/>
            <geom name="ring_medial_link" size="0.01 0.012 0.0165" pos="0 0 0.0185" mass="0.037" material="lp_motor"/>
            <body name="ring_distal" pos="0 0 0.0361" gravcomp="1">
              <joint name="ring_dip" class="dip"/>
              <geom name="ring_distal_link" size="0.01 0.012 0.015" pos="0 0 0.017" mass="0.008" material="lp_link"/>
              <geom name="ring_fingertip" type="capsule" size="0.01 0.005" pos="0 0 0.033" mass="0.008" material="lp_tip"/>
              <site name="ring_tip" pos="0.01 0 0.034" size="0.002" type="sphere"/>
              <site name="ring_end" pos="0 0 0.048" size="0.002" type="sphere"/>
              <site name="ring_pad" type="capsule" size="0.016 0.01" pos="0 0 0.032"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="thumb_swing" joint="thumb_swing" class="thumb_swing"/>
    <position name="thumb_roll" joint="thumb_roll" class="thumb_roll"/>
    <position name="thumb_mcp" joint="thumb_mcp" class="thumb_mcp"/>
    <position name="thumb_ip" joint="thumb_ip" class="thumb_ip"/>
    <position name="index_side" joint="index_side" class="side"/>
    <position name="index_mcp" joint="index_mcp" class="mcp"/>
    <position name="index_pip" joint="index_pip" class="pip"/>
    <position name="index_dip" joint="index_dip" class="dip"/>
    <position name="middle_side" joint="middle_side" class="side"/>
    <position name="middle_mcp" joint="middle_mcp" class="mcp"/>
    <position name="middle_pip" joint="middle_pip" class="pip"/>
    <position name="middle_dip" joint="middle_dip" class="dip"/>
    <position name="ring_side" joint="ring_side" class="side"/>
    <position name="ring_mcp" joint="ring_mcp" class="mcp"/>
    <position name="ring_pip" joint="ring_pip" class="pip"/>
    <position name="ring_dip" joint="ring_dip" class="dip"/>
  </actuator>

  <sensor>
    <touch name="thumb_touch" site="thumb_pad"/>
    <touch name="index_touch" site="index_pad"/>
    <touch name="middle_touch" site="middle_pad"/>
    <touch name="ring_touch" site="ring_pad"/>
  </sensor>
</mujoco>
