<!-- A four-finger hand in the style of MuJoCo Menagerie's wonik_allegro/right_hand.xml (written for the
     tests; the numbers are not the Allegro's). Root body away from the origin, default classes with
     childclass, capsule fingertips set by a default class, tips given as sites (ff, mf) and bodies (rf, th). -->
<mujoco model="capsule_hand">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <option integrator="implicitfast"/>

  <default>
    <default class="capsule_hand">
      <joint axis="0 1 0" damping="0.1" armature="0.001" frictionloss="0.01"/>
      <position kp="1"/>
      <geom density="800"/>
      <site size="0.002" group="4"/>
      <default class="visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" material="black"/>
      </default>
      <default class="collision">
        <geom group="3" type="box"/>
        <default class="link">
          <geom size="0.0098 0.01 0.0165" pos="0 0 0.0165"/>
        </default>
        <default class="fingertip">
          <geom type="capsule" size="0.012 0.008" pos="0 0 0.016"/>
        </default>
      </default>
      <default class="base"><joint axis="0 0 1" range="-0.47 0.47"/></default>
      <default class="proximal"><joint range="-0.196 1.61"/></default>
      <default class="medial"><joint range="-0.174 1.709"/></default>
      <default class="distal"><joint range="-0.227 1.618"/></default>
      <default class="thumb_base"><joint axis="-1 0 0" range="0.263 1.396"/></default>
    </default>
  </default>

  <asset>
    <material name="black" rgba="0.2 0.2 0.2 1"/>
    <mesh name="palm" file="palm.obj"/>
  </asset>

  <worldbody>
    <body name="palm" pos="0 0 0.095" quat="1 0 0 1" childclass="capsule_hand">
      <inertial mass="0.4154" pos="0 0 0.0475" diaginertia="1e-4 1e-4 1e-4"/>
      <geom class="visual" mesh="palm"/>
      <geom class="collision" size="0.0204 0.0565 0.0475" pos="-0.0093 0 -0.0475"/>
      <!-- index -->
      <body name="ff_base" pos="0 0.0435 -0.001542" quat="0.999048 -0.0436194 0 0">
        <joint name="ffj0" class="base"/>
        <geom class="collision" size="0.0098 0.01375 0.0082" pos="0 0 0.0082"/>
        <body name="ff_proximal" pos="0 0 0.0164">
          <joint name="ffj1" class="proximal"/>
          <geom class="collision" size="0.0098 0.01375 0.027" pos="0 0 0.027"/>
          <body name="ff_medial" pos="0 0 0.054">
            <joint name="ffj2" class="medial"/>
            <geom class="link"/>
            <body name="ff_distal" pos="0 0 0.0384">
              <joint name="ffj3" class="distal"/>
              <geom class="fingertip"/>
              <site name="ff_tip" pos="0 0 0.016"/>
            </body>
          </body>
        </body>
      </body>
      <!-- middle -->
      <body name="mf_base" pos="0 0 0.0007">
        <joint name="mfj0" class="base"/>
        <geom class="collision" size="0.0098 0.01375 0.0082" pos="0 0 0.0082"/>
        <body name="mf_proximal" pos="0 0 0.0164">
          <joint name="mfj1" class="proximal"/>
          <geom class="collision" size="0.0098 0.01375 0.027" pos="0 0 0.027"/>
          <body name="mf_medial" pos="0 0 0.054">
            <joint name="mfj2" class="medial"/>
            <geom class="link"/>
            <body name="mf_distal" pos="0 0 0.0384">
              <joint name="mfj3" class="distal"/>
              <geom class="fingertip"/>
              <!-- a site turned about the capsule axis: the surface is expressed in the site's axes -->
              <site name="mf_tip" pos="0 0 0.016" quat="0.9238795 0 0 0.3826834"/>
            </body>
          </body>
        </body>
      </body>
      <!-- ring -->
      <body name="rf_base" pos="0 -0.0435 -0.001542" quat="0.999048 0.0436194 0 0">
        <joint name="rfj0" class="base"/>
        <geom class="collision" size="0.0098 0.01375 0.0082" pos="0 0 0.0082"/>
        <body name="rf_proximal" pos="0 0 0.0164">
          <joint name="rfj1" class="proximal"/>
          <geom class="collision" size="0.0098 0.01375 0.027" pos="0 0 0.027"/>
          <body name="rf_medial" pos="0 0 0.054">
            <joint name="rfj2" class="medial"/>
            <geom class="link"/>
            <body name="rf_distal" pos="0 0 0.0384">
              <joint name="rfj3" class="distal"/>
              <body name="rf_tip">
                <geom class="fingertip"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- thumb -->
      <body name="th_base" pos="-0.0182 0.019333 -0.045987" quat="0.477714 -0.521334 -0.521334 -0.477714">
        <joint name="thj0" class="thumb_base"/>
        <geom class="collision" size="0.0179 0.017 0.02275" pos="-0.0179 0.009 0.0145"/>
        <body name="th_proximal" pos="-0.027 0.005 0.0399">
          <joint name="thj1" axis="0 0 -1" range="-0.105 1.163"/>
          <geom class="collision" size="0.0098 0.01375 0.00885" pos="0 0 0.00885"/>
          <body name="th_medial" pos="0 0 0.0177">
            <joint name="thj2" class="proximal"/>
            <geom class="collision" size="0.0098 0.01375 0.0257" pos="0 0 0.0257"/>
            <body name="th_distal" pos="0 0 0.0514">
              <joint name="thj3" class="distal"/>
              <body name="th_tip" pos="0 0 0.006">
                <geom class="collision" type="capsule" fromto="0 0 0.004 0 0.004 0.024" size="0.012"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="palm" body2="ff_base"/>
    <exclude body1="palm" body2="mf_base"/>
    <exclude body1="palm" body2="rf_base"/>
    <exclude body1="palm" body2="th_base"/>
  </contact>

  <actuator>
    <position name="ffa0" joint="ffj0" class="base"/>
    <position name="ffa1" joint="ffj1" class="proximal"/>
  </actuator>
</mujoco>
