<!--
  rspt_jax arena template: floor, four wall slots, the tracker and the target.
  Obstacle slots (boxes and upright cylinders) are appended by rspt_jax.sim.model at load
  time, their number taken from EnvConfig; their pose and size are replaced per environment
  and per episode by the layout generator (rspt_jax.sim.scenes).

  Conventions:
  - Agents move on the floor through planar joints (slide x, slide y, hinge z); their
    collision geoms are spheres (group 3, invisible to the depth camera), their visual
    geoms upright cylinders (group 0, no contacts).
  - Cylinder obstacles collide through a proxy sphere of the same radius centred at the
    agents' sphere height (exact for agents confined to the plane; see model.py).
  - Geom groups: 0 = seen by the depth camera, 3 = collision only.
-->
<mujoco model="rspt_arena">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.05" gravity="0 0 0" integrator="Euler" cone="pyramidal" iterations="4" ls_iterations="8">
    <flag eulerdamp="disable"/>
  </option>
  <custom>
    <numeric name="max_geom_pairs" data="8"/>
  </custom>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1=".35 .35 .38" rgb2=".3 .3 .33"/>
    <material name="floor" texture="grid" texrepeat="20 20"/>
    <material name="wall" rgba=".75 .72 .68 1"/>
    <material name="obstacle" rgba=".55 .6 .7 1"/>
    <material name="tracker" rgba=".15 .35 .95 1"/>
    <material name="target" rgba=".95 .2 .15 1"/>
  </asset>
  <default>
    <geom contype="0" conaffinity="0" condim="1" friction="0 0 0" solref="0.02 1" solimp="0.95 0.99 0.001"/>
    <default class="collide">
      <geom contype="1" conaffinity="1" group="3"/>
    </default>
    <default class="wall">
      <geom type="box" material="wall" contype="1" conaffinity="1"/>
    </default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" material="floor"/>
    <geom name="wall0" class="wall" pos="0 -100 -50" size="1 0.1 1"/>
    <geom name="wall1" class="wall" pos="0 -100 -50" size="1 0.1 1"/>
    <geom name="wall2" class="wall" pos="0 -100 -50" size="1 0.1 1"/>
    <geom name="wall3" class="wall" pos="0 -100 -50" size="1 0.1 1"/>
    <body name="tracker">
      <joint name="tracker_x" type="slide" axis="1 0 0"/>
      <joint name="tracker_y" type="slide" axis="0 1 0"/>
      <joint name="tracker_yaw" type="hinge" axis="0 0 1"/>
      <geom name="tracker_body" class="collide" type="sphere" size="0.3" pos="0 0 0.3" mass="20"/>
      <geom name="tracker_visual" type="cylinder" size="0.3 0.5" pos="0 0 0.5" material="tracker" mass="0"/>
      <site name="camera" pos="0 0 0.8"/>
    </body>
    <body name="target">
      <joint name="target_x" type="slide" axis="1 0 0"/>
      <joint name="target_y" type="slide" axis="0 1 0"/>
      <joint name="target_yaw" type="hinge" axis="0 0 1"/>
      <geom name="target_body" class="collide" type="sphere" size="0.3" pos="0 0 0.3" mass="20"/>
      <geom name="target_visual" type="cylinder" size="0.3 0.85" pos="0 0 0.85" material="target" mass="0"/>
    </body>
  </worldbody>
</mujoco>
