<!-- The built-in DLR-Hand-II-like hand (kincontact.chain.dlr_hand_ii) written the way MuJoCo Menagerie
     writes hands, for the tests: default classes with childclass, a palm away from the origin on a
     <freejoint>, fingertip sites, and the distal joint coupled to the middle one (flex3 = flex2) through
     a fixed tendon and a tendon equality. The tip bodies sit 5 mm before the fingertip centres. -->
<mujoco model="dlr_hand">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="dlr">
      <joint type="hinge" damping="0.01" armature="1e-4"/>
      <geom contype="0" conaffinity="0" group="1" density="1000"/>
      <site size="0.002" group="4"/>
      <default class="abd"><joint axis="1 0 0" range="-0.75 0.75"/></default>
      <default class="flex1"><joint axis="0 1 0" range="-0.3 2.0"/></default>
      <default class="flex"><joint axis="0 1 0" range="0 1.9"/></default>
      <default class="link"><geom type="capsule" size="0.006"/></default>
      <default class="fingertip"><geom type="sphere" size="0.01" pos="0 0 0.005" contype="1" conaffinity="1" group="3"/></default>
    </default>
  </default>

  <worldbody>
    <body name="palm" pos="0.25 -0.1 0.4" quat="0.829561356 0.207390339 -0.311085508 0.414780678" childclass="dlr">
      <freejoint name="palm_root"/>
      <geom type="box" size="0.03 0.06 0.005" pos="0 0 -0.006"/>
      <body name="thumb_base" pos="0 -0.045 0" quat="0.5 0.5 -0.5 0.5">
        <body name="thumb_abd_link">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="thumb_abd" class="abd"/>
          <body name="thumb_flex1_link">
            <joint name="thumb_flex1" class="flex1"/>
            <geom class="link" fromto="0 0 0 0 0 0.055"/>
            <body name="thumb_flex2_link" pos="0 0 0.055">
              <joint name="thumb_flex2" class="flex"/>
              <geom class="link" fromto="0 0 0 0 0 0.025"/>
              <body name="thumb_flex3_link" pos="0 0 0.025">
                <joint name="thumb_flex3" class="flex"/>
                <geom class="link" fromto="0 0 0 0 0 0.02"/>
                <body name="thumb_tip_body" pos="0 0 0.02">
                  <geom class="fingertip"/>
                  <site name="thumb_tip" pos="0 0 0.005"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="index_base" pos="0.015 0.045 0" quat="0.5 -0.5 -0.5 -0.5">
        <body name="index_abd_link">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="index_abd" class="abd"/>
          <body name="index_flex1_link">
            <joint name="index_flex1" class="flex1"/>
            <geom class="link" fromto="0 0 0 0 0 0.055"/>
            <body name="index_flex2_link" pos="0 0 0.055">
              <joint name="index_flex2" class="flex"/>
              <geom class="link" fromto="0 0 0 0 0 0.025"/>
              <body name="index_flex3_link" pos="0 0 0.025">
                <joint name="index_flex3" class="flex"/>
                <geom class="link" fromto="0 0 0 0 0 0.02"/>
                <body name="index_tip_body" pos="0 0 0.02">
                  <geom class="fingertip"/>
                  <site name="index_tip" pos="0 0 0.005"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="middle_base" pos="-0.015 0.045 0" quat="0.5 -0.5 -0.5 -0.5">
        <body name="middle_abd_link">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="middle_abd" class="abd"/>
          <body name="middle_flex1_link">
            <joint name="middle_flex1" class="flex1"/>
            <geom class="link" fromto="0 0 0 0 0 0.055"/>
            <body name="middle_flex2_link" pos="0 0 0.055">
              <joint name="middle_flex2" class="flex"/>
              <geom class="link" fromto="0 0 0 0 0 0.025"/>
              <body name="middle_flex3_link" pos="0 0 0.025">
                <joint name="middle_flex3" class="flex"/>
                <geom class="link" fromto="0 0 0 0 0 0.02"/>
                <body name="middle_tip_body" pos="0 0 0.02">
                  <geom class="fingertip"/>
                  <site name="middle_tip" pos="0 0 0.005"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="thumb_j3j2"><joint joint="thumb_flex3" coef="1"/><joint joint="thumb_flex2" coef="-1"/></fixed>
    <fixed name="index_j3j2"><joint joint="index_flex3" coef="1"/><joint joint="index_flex2" coef="-1"/></fixed>
    <fixed name="middle_j3j2"><joint joint="middle_flex3" coef="1"/><joint joint="middle_flex2" coef="-1"/></fixed>
  </tendon>

  <equality>
    <tendon name="thumb_coupling" tendon1="thumb_j3j2"/>
    <tendon name="index_coupling" tendon1="index_j3j2"/>
    <tendon name="middle_coupling" tendon1="middle_j3j2"/>
  </equality>
</mujoco>
