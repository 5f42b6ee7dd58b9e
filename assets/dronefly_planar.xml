<mujoco model="dronefly_planar">
  <compiler autolimits="true" angle="radian" inertiafromgeom="false"/>
  <option timestep="0.030487804878" gravity="0 0 -0.00981" integrator="RK4">
    <flag contact="disable" autoreset="disable"/>
  </option>
  <size nuserdata="25"/>
  <visual>
    <quality shadowsize="0"/>
    <map znear="0.01" zfar="1000"/>
  </visual>
  <default>
    <default class="/"/>
  </default>
  <asset>
    <texture name="sky" class="/" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.95 0.97 1" width="64" height="64"/>
  </asset>
  <worldbody>
    <light name="sun" class="/" directional="true" castshadow="false" pos="0 0 144.48" dir="0 0.3 -1"/>
    <body name="body">
      <joint name="x" class="/" type="slide" axis="1 0 0"/>
      <joint name="z" class="/" type="slide" axis="0 0 1"/>
      <joint name="pitch" class="/" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" quat="0.893763152903 0 -0.448539214018 0" mass="144.348" diaginertia="369.115536529 1691.15179491 1691.15179491"/>
      <geom name="body" class="/" type="ellipsoid" contype="0" conaffinity="0" size="7.224 2.5284 2.5284" quat="0.893763152903 0 -0.448539214018 0" rgba="0.45 0.3 0.15 1"/>
      <camera name="track" class="/" pos="0 -57.792 4.3344" xyaxes="1 0 0 0 0 1" mode="trackcom"/>
      <body name="left_wing" pos="1.12248345606 2.38392 1.50592708604" quat="1 0 0 0">
        <joint name="left_stroke" class="/" type="hinge" axis="0 0 -1"/>
        <joint name="left_deviation" class="/" type="hinge" axis="1 0 0"/>
        <joint name="left_pitch" class="/" type="hinge" axis="0 -1 0"/>
        <inertial pos="-0.847285798295 4.256 0" mass="0.326" fullinertia="2.81900632533 0.337039816956 3.15587575296 -0.0017629281244 0 0"/>
        <geom name="left_strip0" class="/" type="box" contype="0" conaffinity="0" size="0.970723444857 0.28 0.028" pos="-0.485361722429 0.28 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip1" class="/" type="box" contype="0" conaffinity="0" size="1.43677405238 0.28 0.028" pos="-0.71838702619 0.84 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip2" class="/" type="box" contype="0" conaffinity="0" size="1.66019393632 0.28 0.028" pos="-0.83009696816 1.4 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip3" class="/" type="box" contype="0" conaffinity="0" size="1.80356011478 0.28 0.028" pos="-0.901780057388 1.96 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip4" class="/" type="box" contype="0" conaffinity="0" size="1.90019257251 0.28 0.028" pos="-0.950096286257 2.52 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip5" class="/" type="box" contype="0" conaffinity="0" size="1.96410963471 0.28 0.028" pos="-0.982054817353 3.08 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip6" class="/" type="box" contype="0" conaffinity="0" size="2.00263082561 0.28 0.028" pos="-1.00131541281 3.64 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip7" class="/" type="box" contype="0" conaffinity="0" size="2.02000040675 0.28 0.028" pos="-1.01000020337 4.2 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip8" class="/" type="box" contype="0" conaffinity="0" size="2.0187859518 0.28 0.028" pos="-1.0093929759 4.76 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip9" class="/" type="box" contype="0" conaffinity="0" size="2.00050896985 0.28 0.028" pos="-1.00025448493 5.32 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip10" class="/" type="box" contype="0" conaffinity="0" size="1.96594845256 0.28 0.028" pos="-0.982974226279 5.88 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip11" class="/" type="box" contype="0" conaffinity="0" size="1.91527654831 0.28 0.028" pos="-0.957638274155 6.44 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip12" class="/" type="box" contype="0" conaffinity="0" size="1.84808491533 0.28 0.028" pos="-0.924042457663 7 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip13" class="/" type="box" contype="0" conaffinity="0" size="1.76331105558 0.28 0.028" pos="-0.881655527791 7.56 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip14" class="/" type="box" contype="0" conaffinity="0" size="1.65903117771 0.28 0.028" pos="-0.829515588853 8.12 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip15" class="/" type="box" contype="0" conaffinity="0" size="1.53201316609 0.28 0.028" pos="-0.766006583047 8.68 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip16" class="/" type="box" contype="0" conaffinity="0" size="1.3767330767 0.28 0.028" pos="-0.688366538351 9.24 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip17" class="/" type="box" contype="0" conaffinity="0" size="1.18290105328 0.28 0.028" pos="-0.59145052664 9.8 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip18" class="/" type="box" contype="0" conaffinity="0" size="0.927278558031 0.28 0.028" pos="-0.463639279015 10.36 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip19" class="/" type="box" contype="0" conaffinity="0" size="0.511942086851 0.28 0.028" pos="-0.255971043425 10.92 0" rgba="0.75 0.8 0.9 0.8"/>
      </body>
      <body name="right_wing" pos="1.12248345606 -2.38392 1.50592708604" quat="1 0 0 0">
        <joint name="right_stroke" class="/" type="hinge" axis="0 0 1"/>
        <joint name="right_deviation" class="/" type="hinge" axis="-1 0 0"/>
        <joint name="right_pitch" class="/" type="hinge" axis="0 -1 0"/>
        <inertial pos="-0.847285798295 -4.256 0" mass="0.326" fullinertia="2.81900632533 0.337039816956 3.15587575296 0.0017629281244 0 0"/>
        <geom name="right_strip0" class="/" type="box" contype="0" conaffinity="0" size="0.970723444857 0.28 0.028" pos="-0.485361722429 -0.28 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip1" class="/" type="box" contype="0" conaffinity="0" size="1.43677405238 0.28 0.028" pos="-0.71838702619 -0.84 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip2" class="/" type="box" contype="0" conaffinity="0" size="1.66019393632 0.28 0.028" pos="-0.83009696816 -1.4 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip3" class="/" type="box" contype="0" conaffinity="0" size="1.80356011478 0.28 0.028" pos="-0.901780057388 -1.96 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip4" class="/" type="box" contype="0" conaffinity="0" size="1.90019257251 0.28 0.028" pos="-0.950096286257 -2.52 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip5" class="/" type="box" contype="0" conaffinity="0" size="1.96410963471 0.28 0.028" pos="-0.982054817353 -3.08 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip6" class="/" type="box" contype="0" conaffinity="0" size="2.00263082561 0.28 0.028" pos="-1.00131541281 -3.64 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip7" class="/" type="box" contype="0" conaffinity="0" size="2.02000040675 0.28 0.028" pos="-1.01000020337 -4.2 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip8" class="/" type="box" contype="0" conaffinity="0" size="2.0187859518 0.28 0.028" pos="-1.0093929759 -4.76 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip9" class="/" type="box" contype="0" conaffinity="0" size="2.00050896985 0.28 0.028" pos="-1.00025448493 -5.32 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip10" class="/" type="box" contype="0" conaffinity="0" size="1.96594845256 0.28 0.028" pos="-0.982974226279 -5.88 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip11" class="/" type="box" contype="0" conaffinity="0" size="1.91527654831 0.28 0.028" pos="-0.957638274155 -6.44 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip12" class="/" type="box" contype="0" conaffinity="0" size="1.84808491533 0.28 0.028" pos="-0.924042457663 -7 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip13" class="/" type="box" contype="0" conaffinity="0" size="1.76331105558 0.28 0.028" pos="-0.881655527791 -7.56 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip14" class="/" type="box" contype="0" conaffinity="0" size="1.65903117771 0.28 0.028" pos="-0.829515588853 -8.12 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip15" class="/" type="box" contype="0" conaffinity="0" size="1.53201316609 0.28 0.028" pos="-0.766006583047 -8.68 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip16" class="/" type="box" contype="0" conaffinity="0" size="1.3767330767 0.28 0.028" pos="-0.688366538351 -9.24 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip17" class="/" type="box" contype="0" conaffinity="0" size="1.18290105328 0.28 0.028" pos="-0.59145052664 -9.8 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip18" class="/" type="box" contype="0" conaffinity="0" size="0.927278558031 0.28 0.028" pos="-0.463639279015 -10.36 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip19" class="/" type="box" contype="0" conaffinity="0" size="0.511942086851 0.28 0.028" pos="-0.255971043425 -10.92 0" rgba="0.75 0.8 0.9 0.8"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left_stroke" class="/" gear="1" joint="left_stroke"/>
    <motor name="left_deviation" class="/" gear="1" joint="left_deviation"/>
    <motor name="left_pitch" class="/" gear="1" joint="left_pitch"/>
    <motor name="right_stroke" class="/" gear="1" joint="right_stroke"/>
    <motor name="right_deviation" class="/" gear="1" joint="right_deviation"/>
    <motor name="right_pitch" class="/" gear="1" joint="right_pitch"/>
  </actuator>
  <custom>
    <numeric name="mjhover" data="1 0"/>
  </custom>
</mujoco>
