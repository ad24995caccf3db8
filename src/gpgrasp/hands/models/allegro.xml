<!--
  Allegro Hand (Wonik Robotics), right hand, written for gpgrasp from the published kinematics
  of the v4 finger design (the same as v3): finger links 16.4 mm (joint 0 to 1), 54 mm,
  38.4 mm and 26.7 mm to the centre of the 12 mm fingertip; thumb links 17.7 mm, 51.4 mm and
  42.3 mm to its fingertip centre; index and ring knuckles 43.5 mm either side of the middle
  finger, tilted 5 degrees outwards; the joint limits of Wonik's description.

  Frame of the root body "palm" = gpgrasp's palm frame: origin at the centre of the palm's
  front face, z out of the palm (the side the fingers close to), x towards the fingertips,
  y from the index towards the ring finger. Every finger body has z along the link and flexes
  about +y, closing towards its +x side (the pad side).

  Joint numbers of the real hand: index 0-3, middle 4-7, ring 8-11, thumb 12-15; gpgrasp's
  actuated order (allegro.toml) is thumb, index, middle, ring. Collision geometry: boxes sized
  to the links (19.6 mm x 27 mm), capsules of radius 12 mm for the fingertips. Total mass 1.03 kg.
  Finger links are gravity-compensated (gravcomp), as the hand's controller does.
  Joint servos: the published MJCF's stiffness, kp = 24 N m/rad (kv 0.05, armature 0.001 and
  implicitfast keep it stable), within the real servos' 0.7 N m. At kp = 2, the value of earlier
  releases, a fingertip 10 cm out gave way 1 cm under 2 N and lifted objects turned 15-30 degrees
  in the hand; on the tuning set (built-in objects, seeds 0 and 1, 3 grasps x 5 trials) kp = 24
  lifted 59 of 150 trials against 41 (kp = 8: 23 against 21 on seed 0).
-->
<mujoco model="allegro">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast"/>

  <default>
    <default class="allegro">
      <joint axis="0 1 0" damping="0.02" armature="0.001" frictionloss="0.0005"/>
      <geom type="box" friction="1 0.005 0.0001" condim="4" solref="0.004 1"/>
      <position kp="24" kv="0.05" forcerange="-0.7 0.7"/>
      <site group="4" rgba="0.9 0.3 0.2 0.3"/>
      <default class="twist">
        <joint axis="0 0 1" range="-0.47 0.47"/>
        <position ctrlrange="-0.47 0.47"/>
      </default>
      <default class="mcp">
        <joint range="-0.196 1.61"/>
        <position ctrlrange="-0.196 1.61"/>
      </default>
      <default class="pip">
        <joint range="-0.174 1.709"/>
        <position ctrlrange="-0.174 1.709"/>
      </default>
      <default class="dip">
        <joint range="-0.227 1.618"/>
        <position ctrlrange="-0.227 1.618"/>
      </default>
      <default class="thumb_rot">
        <joint axis="-1 0 0" range="0.263 1.396"/>
        <position ctrlrange="0.263 1.396"/>
      </default>
      <default class="thumb_abd">
        <joint axis="0 0 1" range="-0.105 1.163"/>
        <position ctrlrange="-0.105 1.163"/>
      </default>
      <default class="thumb_mcp">
        <joint range="-0.189 1.644"/>
        <position ctrlrange="-0.189 1.644"/>
      </default>
      <default class="thumb_ip">
        <joint range="-0.162 1.719"/>
        <position ctrlrange="-0.162 1.719"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="al_palm" rgba="0.18 0.18 0.20 1"/>
    <material name="al_link" rgba="0.28 0.28 0.30 1"/>
    <material name="al_link_alt" rgba="0.36 0.36 0.38 1"/>
    <material name="al_tip" rgba="0.92 0.92 0.90 1"/>
  </asset>

  <worldbody>
    <body name="palm" childclass="allegro">
      <geom name="palm_plate" size="0.04835 0.0567 0.0204" pos="0.00085 0 -0.0204" mass="0.50"
            material="al_palm"/>
      <site name="palm_centre" size="0.005" type="sphere"/>
      <!-- thumb: mounted behind the palm, on the index side -->
      <body name="thumb_base" pos="0.001513 -0.019333 -0.0295" quat="0.706434 0.706434 -0.030844 -0.030844" gravcomp="1">
        <joint name="thumb_j0" class="thumb_rot"/>
        <geom name="thumb_base_link" size="0.018 0.017 0.0225" pos="-0.018 0.009 0.0145" mass="0.018" material="al_link_alt"/>
        <body name="thumb_proximal" pos="-0.027 0.005 0.0399" gravcomp="1">
          <joint name="thumb_j1" class="thumb_abd"/>
          <geom name="thumb_proximal_link" size="0.0098 0.0135 0.00885" pos="0 0 0.00885" mass="0.012" material="al_link"/>
          <body name="thumb_medial" pos="0 0 0.0177" gravcomp="1">
            <joint name="thumb_j2" class="thumb_mcp"/>
            <geom name="thumb_medial_link" size="0.0098 0.0135 0.0257" pos="0 0 0.0257" mass="0.038" material="al_link_alt"/>
            <body name="thumb_distal" pos="0 0 0.0514" gravcomp="1">
              <joint name="thumb_j3" class="thumb_ip"/>
              <geom name="thumb_distal_link" size="0.0098 0.0135 0.01565" pos="0 0 0.01565" mass="0.023" material="al_link"/>
              <geom name="thumb_fingertip" type="capsule" size="0.012 0.0045" pos="0 0 0.0378" mass="0.017" material="al_tip"/>
              <site name="thumb_tip" pos="0.012 0 0.0423" size="0.002" type="sphere"/>
              <site name="thumb_pad" type="capsule" size="0.018 0.018" pos="0 0 0.027"/>
            </body>
          </body>
        </body>
      </body>
      <!-- index finger -->
      <body name="index_base" pos="0.045958 -0.0435 -0.0113" quat="0.030844 0.706434 -0.030844 0.706434" gravcomp="1">
        <joint name="index_j0" class="twist"/>
        <geom name="index_base_link" size="0.0098 0.0135 0.0082" pos="0 0 0.0082" mass="0.012" material="al_link_alt"/>
        <body name="index_proximal" pos="0 0 0.0164" gravcomp="1">
          <joint name="index_j1" class="mcp"/>
          <geom name="index_proximal_link" size="0.0098 0.0135 0.027" pos="0 0 0.027" mass="0.065" material="al_link"/>
          <body name="index_medial" pos="0 0 0.054" gravcomp="1">
            <joint name="index_j2" class="pip"/>
            <geom name="index_medial_link" size="0.0098 0.0135 0.0192" pos="0 0 0.0192" mass="0.036" material="al_link_alt"/>
            <body name="index_distal" pos="0 0 0.0384" gravcomp="1">
              <joint name="index_j3" class="dip"/>
              <geom name="index_distal_link" size="0.0098 0.0135 0.00785" pos="0 0 0.00785" mass="0.010" material="al_link"/>
              <geom name="index_fingertip" type="capsule" size="0.012 0.0045" pos="0 0 0.0222" mass="0.017" material="al_tip"/>
              <site name="index_tip" pos="0.012 0 0.0267" size="0.002" type="sphere"/>
              <site name="index_pad" type="capsule" size="0.018 0.0105" pos="0 0 0.0195"/>
            </body>
          </body>
        </body>
      </body>
      <!-- middle finger -->
      <body name="middle_base" pos="0.0482 0 -0.0113" quat="0 0.70710678 0 0.70710678" gravcomp="1">
        <joint name="middle_j0" class="twist"/>
        <geom name="middle_base_link" size="0.0098 0.0135 0.0082" pos="0 0 0.0082" mass="0.012" material="al_link_alt"/>
        <body name="middle_proximal" pos="0 0 0.0164" gravcomp="1">
          <joint name="middle_j1" class="mcp"/>
          <geom name="middle_proximal_link" size="0.0098 0.0135 0.027" pos="0 0 0.027" mass="0.065" material="al_link"/>
          <body name="middle_medial" pos="0 0 0.054" gravcomp="1">
            <joint name="middle_j2" class="pip"/>
            <geom name="middle_medial_link" size="0.0098 0.0135 0.0192" pos="0 0 0.0192" mass="0.036" material="al_link_alt"/>
            <body name="middle_distal" pos="0 0 0.0384" gravcomp="1">
              <joint name="middle_j3" class="dip"/>
              <geom name="middle_distal_link" size="0.0098 0.0135 0.00785" pos="0 0 0.00785" mass="0.010" material="al_link"/>
              <geom name="middle_fingertip" type="capsule" size="0.012 0.0045" pos="0 0 0.0222" mass="0.017" material="al_tip"/>
              <site name="middle_tip" pos="0.012 0 0.0267" size="0.002" type="sphere"/>
              <site name="middle_pad" type="capsule" size="0.018 0.0105" pos="0 0 0.0195"/>
            </body>
          </body>
        </body>
      </body>
      <!-- ring finger -->
      <body name="ring_base" pos="0.045958 0.0435 -0.0113" quat="-0.030844 0.706434 0.030844 0.706434" gravcomp="1">
        <joint name="ring_j0" class="twist"/>
        <geom name="ring_base_link" size="0.0098 0.0135 0.0082" pos="0 0 0.0082" mass="0.012" material="al_link_alt"/>
        <body name="ring_proximal" pos="0 0 0.0164" gravcomp="1">
          <joint name="ring_j1" class="mcp"/>
          <geom name="ring_proximal_link" size="0.0098 0.0135 0.027" pos="0 0 0.027" mass="0.065" material="al_link"/>
          <body name="ring_medial" pos="0 0 0.054" gravcomp="1">
            <joint name="ring_j2" class="pip"/>
            <geom name="ring_medial_link" size="0.0098 0.0135 0.0192" pos="0 0 0.0192" mass="0.036" material="al_link_alt"/>
            <body name="ring_distal" pos="0 0 0.0384" gravcomp="1">
              <joint name="ring_j3" class="dip"/>
              <geom name="ring_distal_link" size="0.0098 0.0135 0.00785" pos="0 0 0.00785" mass="0.010" material="al_link"/>
              <geom name="ring_fingertip" type="capsule" size="0.012 0.0045" pos="0 0 0.0222" mass="0.017" material="al_tip"/>
              <site name="ring_tip" pos="0.012 0 0.0267" size="0.002" type="sphere"/>
              <site name="ring_pad" type="capsule" size="0.018 0.0105" pos="0 0 0.0195"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- adjacent links (the palm is static, so MuJoCo's parent filter does not cover it) -->
    <exclude body1="palm" body2="thumb_base"/>
    <exclude body1="palm" body2="index_base"/>
    <exclude body1="palm" body2="middle_base"/>
    <exclude body1="palm" body2="ring_base"/>
    <!-- the thumb's second link turns beside the palm's edge on its mount -->
    <exclude body1="palm" body2="thumb_proximal"/>
  </contact>

  <actuator>
    <position name="thumb_j0" joint="thumb_j0" class="thumb_rot"/>
    <position name="thumb_j1" joint="thumb_j1" class="thumb_abd"/>
    <position name="thumb_j2" joint="thumb_j2" class="thumb_mcp"/>
    <position name="thumb_j3" joint="thumb_j3" class="thumb_ip"/>
    <position name="index_j0" joint="index_j0" class="twist"/>
    <position name="index_j1" joint="index_j1" class="mcp"/>
    <position name="index_j2" joint="index_j2" class="pip"/>
    <position name="index_j3" joint="index_j3" class="dip"/>
    <position name="middle_j0" joint="middle_j0" class="twist"/>
    <position name="middle_j1" joint="middle_j1" class="mcp"/>
    <position name="middle_j2" joint="middle_j2" class="pip"/>
    <position name="middle_j3" joint="middle_j3" class="dip"/>
    <position name="ring_j0" joint="ring_j0" class="twist"/>
    <position name="ring_j1" joint="ring_j1" class="mcp"/>
    <position name="ring_j2" joint="ring_j2" class="pip"/>
    <position name="ring_j3" joint="ring_j3" class="dip"/>
  </actuator>

  <sensor>
    <touch name="thumb_touch" site="thumb_pad"/>
    <touch name="index_touch" site="index_pad"/>
    <touch name="middle_touch" site="middle_pad"/>
    <touch name="ring_touch" site="ring_pad"/>
  </sensor>
</mujoco>
