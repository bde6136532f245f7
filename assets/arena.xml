<!-- The crowd arena: floor, lights and cameras. scr_mj.arena adds the robot, the humans, their
     goal markers and actuators to this file for a given crowd size and dynamics mode. -->
<mujoco model="crowd_arena">
  <compiler angle="radian"/>
  <!-- timestep and contact flag are set by scr_mj.arena for the chosen dynamics mode -->
  <option timestep="0.025" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="1280" offheight="1280"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.05 0.05 0.05"/>
  </visual>
  <asset>
    <texture name="grid_texture" type="2d" builtin="checker" rgb1="0.93 0.93 0.93" rgb2="0.85 0.85 0.85"
             width="512" height="512" mark="edge" markrgb="0.75 0.75 0.75"/>
    <material name="floor_material" texture="grid_texture" texrepeat="12 12" reflectance="0"/>
  </asset>
  <worldbody>
    <!-- contype/conaffinity 2 against the agents' 1: agents never touch the floor -->
    <geom name="floor" type="plane" size="12 12 0.1" material="floor_material"
          contype="2" conaffinity="2"/>
    <light name="light_top" pos="0 0 12" dir="0 0 -1" directional="true" castshadow="false"
           diffuse="0.6 0.6 0.6"/>
    <light name="light_side" pos="-6 -8 8" dir="0.5 0.7 -0.6" castshadow="false"
           diffuse="0.3 0.3 0.3"/>
    <!-- orthographic, 12 m tall: the +-6 m square of CrowdNav's videos, discs at true size -->
    <camera name="top" pos="0 0 12" xyaxes="1 0 0 0 1 0" projection="orthographic" fovy="12"/>
    <!-- 45 degrees down at the origin from 12 m: the crowd fills the view, the robot's start
         (y = -4) stays in it -->
    <camera name="perspective" pos="0 -8.5 8.5" xyaxes="1 0 0 0 0.707 0.707" fovy="45"/>
  </worldbody>
</mujoco>
