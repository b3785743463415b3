<!--
  AIBO-like quadruped for mjx_quad (after K. Wiley, "Observations on the Evolution of Neural
  Networks for the Control of a Simulated Quadruped Robot", section "The Body Plan").

  Frame: z up, the robot faces +x; hips and knees are hinges about the lateral (y) axis, so the
  legs swing fore and aft along the sides of the body.

  Dimensions and masses (a small dog-like robot, about the size of a Sony AIBO ERS-7):
    torso   box 0.30 x 0.14 x 0.08 m, 1.20 kg        (torso length 0.30 m)
    head    sphere r 0.055 m on a short neck, 0.55 kg, centre 0.20 m ahead of the torso centre
            and 0.06 m above it: the "heavy head" ahead of the front hips
    thigh   capsule r 0.016 m, 0.09 m long, 0.08 kg   (hip at x = +-0.11, y = +-0.086)
    shin    capsule r 0.012 m, 0.075 m long, 0.05 kg
    foot    sphere  r 0.018 m at 0.09 m below the knee, 0.02 kg
    total   2.35 kg; hip height when standing straight 0.198 m (torso centre 0.218 m)
  Joint ranges: hip -1.6..1.6 rad, knee -2.4..2.4 rad (both ways, so legs can fold flat).
  Actuators: velocity servos, kv = 4 N m s/rad on joints with 0.02 kg m^2 of armature (the servo's
  reflected inertia): with dt 5 ms, dt kv / I ~ 0.9, so explicit Euler tracks a target velocity
  within about one step, like ODE's velocity motors, and stays stable. (An implicit integrator
  would let a stiffer kv through, but MJX's implicitfast keeps kv in the implicit step even when
  the force is clamped, which slowed saturated joints about 5x against the C engine.) Force range
  +-1.0 N m is the default joint strength (mjx_quad overrides it per run through actuator_forcerange).
  Contacts: only the floor touches the robot, through explicit pairs (feet, shins, torso, head);
  mjx_quad sets the floor friction through pair_friction (default 0.2, as in the paper) and the
  floor pitch by tilting gravity.
-->
<mujoco model="quadruped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="4" ls_iterations="6" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 1 0" damping="0.05" armature="0.02"/>
    <geom contype="0" conaffinity="0" density="0" rgba="0.85 0.85 0.8 1"/>
    <velocity kv="4" forcelimited="true" forcerange="-1.0 1.0" ctrllimited="true" ctrlrange="-6 6"/>
    <default class="hip"><joint range="-1.6 1.6"/></default>
    <default class="knee"><joint range="-2.4 2.4"/></default>
    <default class="thigh"><geom type="capsule" size="0.016" fromto="0 0 0 0 0 -0.09" mass="0.08" rgba="0.3 0.3 0.35 1"/></default>
    <default class="shin"><geom type="capsule" size="0.012" fromto="0 0 -0.005 0 0 -0.08" mass="0.05" rgba="0.35 0.35 0.4 1"/></default>
    <default class="foot"><geom type="sphere" size="0.018" pos="0 0 -0.09" mass="0.02" rgba="0.9 0.4 0.1 1"/></default>
  </default>

  <visual><global offwidth="640" offheight="480"/></visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <body name="torso" pos="0 0 0.218">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0.2 -1.1 0.35" xyaxes="1 0 0 0 0.3 1"/>
      <geom name="torso" type="box" size="0.15 0.07 0.04" mass="1.2"/>
      <geom name="neck" type="capsule" fromto="0.13 0 0.02 0.19 0 0.05" size="0.015" mass="0.05"/>
      <geom name="head" type="sphere" size="0.055" pos="0.20 0 0.06" mass="0.5" rgba="0.9 0.9 0.85 1"/>
      <site name="imu" pos="0 0 0"/>
      <body name="fl_thigh" pos="0.11 0.086 -0.02">
        <joint name="fl_hip" class="hip"/>
        <geom name="fl_thigh" class="thigh"/>
        <body name="fl_shin" pos="0 0 -0.09">
          <joint name="fl_knee" class="knee"/>
          <geom name="fl_shin" class="shin"/>
          <geom name="fl_foot" class="foot"/>
        </body>
      </body>
      <body name="fr_thigh" pos="0.11 -0.086 -0.02">
        <joint name="fr_hip" class="hip"/>
        <geom name="fr_thigh" class="thigh"/>
        <body name="fr_shin" pos="0 0 -0.09">
          <joint name="fr_knee" class="knee"/>
          <geom name="fr_shin" class="shin"/>
          <geom name="fr_foot" class="foot"/>
        </body>
      </body>
      <body name="rl_thigh" pos="-0.11 0.086 -0.02">
        <joint name="rl_hip" class="hip"/>
        <geom name="rl_thigh" class="thigh"/>
        <body name="rl_shin" pos="0 0 -0.09">
          <joint name="rl_knee" class="knee"/>
          <geom name="rl_shin" class="shin"/>
          <geom name="rl_foot" class="foot"/>
        </body>
      </body>
      <body name="rr_thigh" pos="-0.11 -0.086 -0.02">
        <joint name="rr_hip" class="hip"/>
        <geom name="rr_thigh" class="thigh"/>
        <body name="rr_shin" pos="0 0 -0.09">
          <joint name="rr_knee" class="knee"/>
          <geom name="rr_shin" class="shin"/>
          <geom name="rr_foot" class="foot"/>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <pair name="fl_foot" geom1="floor" geom2="fl_foot" condim="3" friction="0.2 0.2"/>
    <pair name="fr_foot" geom1="floor" geom2="fr_foot" condim="3" friction="0.2 0.2"/>
    <pair name="rl_foot" geom1="floor" geom2="rl_foot" condim="3" friction="0.2 0.2"/>
    <pair name="rr_foot" geom1="floor" geom2="rr_foot" condim="3" friction="0.2 0.2"/>
    <pair name="fl_shin" geom1="floor" geom2="fl_shin" condim="3" friction="0.2 0.2"/>
    <pair name="fr_shin" geom1="floor" geom2="fr_shin" condim="3" friction="0.2 0.2"/>
    <pair name="rl_shin" geom1="floor" geom2="rl_shin" condim="3" friction="0.2 0.2"/>
    <pair name="rr_shin" geom1="floor" geom2="rr_shin" condim="3" friction="0.2 0.2"/>
    <pair name="torso" geom1="floor" geom2="torso" condim="3" friction="0.2 0.2"/>
    <pair name="head" geom1="floor" geom2="head" condim="3" friction="0.2 0.2"/>
  </contact>

  <actuator>
    <velocity name="fl_hip" joint="fl_hip"/>
    <velocity name="fl_knee" joint="fl_knee"/>
    <velocity name="fr_hip" joint="fr_hip"/>
    <velocity name="fr_knee" joint="fr_knee"/>
    <velocity name="rl_hip" joint="rl_hip"/>
    <velocity name="rl_knee" joint="rl_knee"/>
    <velocity name="rr_hip" joint="rr_hip"/>
    <velocity name="rr_knee" joint="rr_knee"/>
  </actuator>

  <sensor>
    <framequat name="torso_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
