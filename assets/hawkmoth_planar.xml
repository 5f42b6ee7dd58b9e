<mujoco model="hawkmoth_planar">
  <compiler autolimits="true" angle="radian" inertiafromgeom="false"/>
  <option timestep="0.190114068441" gravity="0 0 -0.00981" integrator="RK4">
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
    <light name="sun" class="/" directional="true" castshadow="false" pos="0 0 450" dir="0 0.3 -1"/>
    <body name="body">
      <joint name="x" class="/" type="slide" axis="1 0 0"/>
      <joint name="z" class="/" type="slide" axis="0 0 1"/>
      <joint name="pitch" class="/" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" quat="0.939692620786 0 -0.342020143326 0" mass="1554" diaginertia="15540 165112.5 165112.5"/>
      <geom name="body" class="/" type="ellipsoid" contype="0" conaffinity="0" size="22.5 5 5" quat="0.939692620786 0 -0.342020143326 0" rgba="0.45 0.3 0.15 1"/>
      <camera name="track" class="/" pos="0 -180 13.5" xyaxes="1 0 0 0 0 1" mode="trackcom"/>
      <body name="left_wing" pos="6.89439998807 5 5.78508848718" quat="1 0 0 0">
        <joint name="left_stroke" class="/" type="hinge" axis="0 0 -1"/>
        <joint name="left_deviation" class="/" type="hinge" axis="1 0 0"/>
        <joint name="left_pitch" class="/" type="hinge" axis="0 -1 0"/>
        <inertial pos="-4.95376460729 19.722 0" mass="47" fullinertia="8727.20100131 1641.29535031 10367.968853 -324.95052112 0 0"/>
        <geom name="left_strip0" class="/" type="box" contype="0" conaffinity="0" size="7.81685602916 1.2975 0.12975" pos="-3.90842801458 1.2975 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip1" class="/" type="box" contype="0" conaffinity="0" size="9.98532285339 1.2975 0.12975" pos="-4.99266142669 3.8925 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip2" class="/" type="box" contype="0" conaffinity="0" size="10.8114751541 1.2975 0.12975" pos="-5.40573757705 6.4875 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip3" class="/" type="box" contype="0" conaffinity="0" size="11.2486331912 1.2975 0.12975" pos="-5.6243165956 9.0825 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip4" class="/" type="box" contype="0" conaffinity="0" size="11.469874787 1.2975 0.12975" pos="-5.73493739349 11.6775 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip5" class="/" type="box" contype="0" conaffinity="0" size="11.5448143829 1.2975 0.12975" pos="-5.77240719145 14.2725 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip6" class="/" type="box" contype="0" conaffinity="0" size="11.5086633087 1.2975 0.12975" pos="-5.75433165436 16.8675 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip7" class="/" type="box" contype="0" conaffinity="0" size="11.3813152127 1.2975 0.12975" pos="-5.69065760637 19.4625 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip8" class="/" type="box" contype="0" conaffinity="0" size="11.1745138199 1.2975 0.12975" pos="-5.58725690995 22.0575 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip9" class="/" type="box" contype="0" conaffinity="0" size="10.895019415 1.2975 0.12975" pos="-5.44750970748 24.6525 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip10" class="/" type="box" contype="0" conaffinity="0" size="10.5461107139 1.2975 0.12975" pos="-5.27305535697 27.2475 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip11" class="/" type="box" contype="0" conaffinity="0" size="10.1282518314 1.2975 0.12975" pos="-5.06412591569 29.8425 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip12" class="/" type="box" contype="0" conaffinity="0" size="9.63922892245 1.2975 0.12975" pos="-4.81961446122 32.4375 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip13" class="/" type="box" contype="0" conaffinity="0" size="9.0738130743 1.2975 0.12975" pos="-4.53690653715 35.0325 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip14" class="/" type="box" contype="0" conaffinity="0" size="8.42280096962 1.2975 0.12975" pos="-4.21140048481 37.6275 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip15" class="/" type="box" contype="0" conaffinity="0" size="7.67094590832 1.2975 0.12975" pos="-3.83547295416 40.2225 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip16" class="/" type="box" contype="0" conaffinity="0" size="6.79241851461 1.2975 0.12975" pos="-3.39620925731 42.8175 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip17" class="/" type="box" contype="0" conaffinity="0" size="5.73943395145 1.2975 0.12975" pos="-2.86971697572 45.4125 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip18" class="/" type="box" contype="0" conaffinity="0" size="4.40487397919 1.2975 0.12975" pos="-2.2024369896 48.0075 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="left_strip19" class="/" type="box" contype="0" conaffinity="0" size="2.34563398068 1.2975 0.12975" pos="-1.17281699034 50.6025 0" rgba="0.75 0.8 0.9 0.8"/>
      </body>
      <body name="right_wing" pos="6.89439998807 -5 5.78508848718" quat="1 0 0 0">
        <joint name="right_stroke" class="/" type="hinge" axis="0 0 1"/>
        <joint name="right_deviation" class="/" type="hinge" axis="-1 0 0"/>
        <joint name="right_pitch" class="/" type="hinge" axis="0 -1 0"/>
        <inertial pos="-4.95376460729 -19.722 0" mass="47" fullinertia="8727.20100131 1641.29535031 10367.968853 324.95052112 0 0"/>
        <geom name="right_strip0" class="/" type="box" contype="0" conaffinity="0" size="7.81685602916 1.2975 0.12975" pos="-3.90842801458 -1.2975 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip1" class="/" type="box" contype="0" conaffinity="0" size="9.98532285339 1.2975 0.12975" pos="-4.99266142669 -3.8925 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip2" class="/" type="box" contype="0" conaffinity="0" size="10.8114751541 1.2975 0.12975" pos="-5.40573757705 -6.4875 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip3" class="/" type="box" contype="0" conaffinity="0" size="11.2486331912 1.2975 0.12975" pos="-5.6243165956 -9.0825 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip4" class="/" type="box" contype="0" conaffinity="0" size="11.469874787 1.2975 0.12975" pos="-5.73493739349 -11.6775 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip5" class="/" type="box" contype="0" conaffinity="0" size="11.5448143829 1.2975 0.12975" pos="-5.77240719145 -14.2725 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip6" class="/" type="box" contype="0" conaffinity="0" size="11.5086633087 1.2975 0.12975" pos="-5.75433165436 -16.8675 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip7" class="/" type="box" contype="0" conaffinity="0" size="11.3813152127 1.2975 0.12975" pos="-5.69065760637 -19.4625 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip8" class="/" type="box" contype="0" conaffinity="0" size="11.1745138199 1.2975 0.12975" pos="-5.58725690995 -22.0575 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip9" class="/" type="box" contype="0" conaffinity="0" size="10.895019415 1.2975 0.12975" pos="-5.44750970748 -24.6525 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip10" class="/" type="box" contype="0" conaffinity="0" size="10.5461107139 1.2975 0.12975" pos="-5.27305535697 -27.2475 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip11" class="/" type="box" contype="0" conaffinity="0" size="10.1282518314 1.2975 0.12975" pos="-5.06412591569 -29.8425 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip12" class="/" type="box" contype="0" conaffinity="0" size="9.63922892245 1.2975 0.12975" pos="-4.81961446122 -32.4375 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip13" class="/" type="box" contype="0" conaffinity="0" size="9.0738130743 1.2975 0.12975" pos="-4.53690653715 -35.0325 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip14" class="/" type="box" contype="0" conaffinity="0" size="8.42280096962 1.2975 0.12975" pos="-4.21140048481 -37.6275 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip15" class="/" type="box" contype="0" conaffinity="0" size="7.67094590832 1.2975 0.12975" pos="-3.83547295416 -40.2225 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip16" class="/" type="box" contype="0" conaffinity="0" size="6.79241851461 1.2975 0.12975" pos="-3.39620925731 -42.8175 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip17" class="/" type="box" contype="0" conaffinity="0" size="5.73943395145 1.2975 0.12975" pos="-2.86971697572 -45.4125 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip18" class="/" type="box" contype="0" conaffinity="0" size="4.40487397919 1.2975 0.12975" pos="-2.2024369896 -48.0075 0" rgba="0.75 0.8 0.9 0.8"/>
        <geom name="right_strip19" class="/" type="box" contype="0" conaffinity="0" size="2.34563398068 1.2975 0.12975" pos="-1.17281699034 -50.6025 0" rgba="0.75 0.8 0.9 0.8"/>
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
