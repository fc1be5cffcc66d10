<!-- A three-finger hand in the style of MuJoCo Menagerie's shadow_hand/right_hand.xml (written for the
     tests; the numbers are not the Shadow hand's). The forearm is free-floating (<freejoint>) and placed
     away from the origin; each finger's distal joint J1 is coupled to its middle joint J2 through a fixed
     tendon and a tendon equality (J1 = J2), as the Shadow hand's underactuated J1/J2 pairs. The fingertips
     are the distal bodies, whose origins are at the J1 joint: the tips file places the surfaces. -->
<mujoco model="floating_hand">
  <compiler angle="radian" autolimits="true"/>
  <option impratio="10"/>

  <default>
    <default class="right_hand">
      <joint axis="1 0 0" damping="0.05" armature="0.0002"/>
      <site size="0.001" rgba="1 0 0 1" group="4"/>
      <default class="plastic">
        <geom solimp="0.5 0.99 0.0001" solref="0.005 1"/>
        <default class="plastic_collision">
          <geom type="box" group="3"/>
        </default>
        <default class="plastic_visual">
          <geom type="box" contype="0" conaffinity="0" group="2"/>
        </default>
      </default>
      <default class="J4"><joint axis="0 -1 0" range="-0.349066 0.349066"/></default>
      <default class="J3"><joint range="-0.261799 1.5708"/></default>
      <default class="J2"><joint range="0 1.5708"/></default>
      <default class="J1"><joint range="0 1.5708"/></default>
    </default>
  </default>

  <worldbody>
    <body name="rh_forearm" childclass="right_hand" pos="0.3 -0.1 0.25" quat="0.5 0.5 -0.5 0.5">
      <freejoint name="rh_root"/>
      <inertial mass="1.8" pos="0 0 0.09" diaginertia="0.01 0.01 0.002"/>
      <geom class="plastic_collision" size="0.03 0.03 0.1" pos="0 0 0.1"/>
      <body name="rh_palm" pos="0 -0.01 0.213">
        <inertial mass="0.3" pos="0 0 0.035" diaginertia="3e-4 3e-4 1e-4"/>
        <geom class="plastic_collision" size="0.031 0.0035 0.049" pos="0.011 0.0085 0.038"/>
        <!-- first finger -->
        <body name="rh_ffknuckle" pos="0.033 0 0.095">
          <joint name="rh_FFJ4" class="J4"/>
          <geom class="plastic_visual" size="0.009 0.009 0.009"/>
          <body name="rh_ffproximal">
            <joint name="rh_FFJ3" class="J3"/>
            <geom class="plastic_collision" size="0.009 0.009 0.0225" pos="0 0 0.0225"/>
            <body name="rh_ffmiddle" pos="0 0 0.045">
              <joint name="rh_FFJ2" class="J2"/>
              <geom class="plastic_collision" size="0.009 0.009 0.0125" pos="0 0 0.0125"/>
              <body name="rh_ffdistal" pos="0 0 0.025">
                <joint name="rh_FFJ1" class="J1"/>
                <geom class="plastic_collision" size="0.008 0.008 0.01" pos="0 0 0.01"/>
              </body>
            </body>
          </body>
        </body>
        <!-- middle finger -->
        <body name="rh_mfknuckle" pos="0.011 0 0.099">
          <joint name="rh_MFJ4" class="J4"/>
          <geom class="plastic_visual" size="0.009 0.009 0.009"/>
          <body name="rh_mfproximal">
            <joint name="rh_MFJ3" class="J3"/>
            <geom class="plastic_collision" size="0.009 0.009 0.0225" pos="0 0 0.0225"/>
            <body name="rh_mfmiddle" pos="0 0 0.045">
              <joint name="rh_MFJ2" class="J2"/>
              <geom class="plastic_collision" size="0.009 0.009 0.0125" pos="0 0 0.0125"/>
              <body name="rh_mfdistal" pos="0 0 0.025">
                <joint name="rh_MFJ1" class="J1"/>
                <geom class="plastic_collision" size="0.008 0.008 0.01" pos="0 0 0.01"/>
              </body>
            </body>
          </body>
        </body>
        <!-- thumb -->
        <body name="rh_thbase" pos="0.034 -0.0085 0.029" quat="0.92388 0 0.382683 0">
          <joint name="rh_THJ5" axis="0 0 -1" range="-1.0472 1.0472"/>
          <geom class="plastic_visual" size="0.011 0.011 0.011"/>
          <body name="rh_thproximal">
            <joint name="rh_THJ4" range="0 1.22173"/>
            <geom class="plastic_collision" size="0.011 0.011 0.019" pos="0 0 0.019"/>
            <body name="rh_thmiddle" pos="0 0 0.038">
              <joint name="rh_THJ2" axis="0 -1 0" range="-0.698132 0.698132"/>
              <geom class="plastic_collision" size="0.01 0.01 0.016" pos="0 0 0.016"/>
              <body name="rh_thdistal" pos="0 0 0.032" quat="0.707107 0 0 -0.707107">
                <joint name="rh_THJ1" range="-0.261799 1.5708"/>
                <geom class="plastic_collision" size="0.009 0.009 0.013" pos="0 0 0.013"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="rh_FFJ0c"><joint joint="rh_FFJ1" coef="1"/><joint joint="rh_FFJ2" coef="-1"/></fixed>
    <fixed name="rh_MFJ0c"><joint joint="rh_MFJ1" coef="1"/><joint joint="rh_MFJ2" coef="-1"/></fixed>
    <!-- an actuation tendon (no equality): not a kinematic coupling -->
    <fixed name="rh_FFJ0"><joint joint="rh_FFJ1" coef="1"/><joint joint="rh_FFJ2" coef="1"/></fixed>
  </tendon>

  <equality>
    <tendon name="rh_ff_coupling" tendon1="rh_FFJ0c"/>
    <tendon name="rh_mf_coupling" tendon1="rh_MFJ0c"/>
  </equality>

  <actuator>
    <position name="rh_A_FFJ0" tendon="rh_FFJ0" kp="0.5" ctrlrange="0 3.1415"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.3 -0.1 0.25 0.5 0.5 -0.5 0.5  0 0.2 0.3 0.3  0 0.2 0.3 0.3  0 0.5 0 0.3"/>
  </keyframe>
</mujoco>
