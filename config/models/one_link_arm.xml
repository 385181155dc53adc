<!-- A one-link arm driven by a motor with first-order dynamics: the structure of the
     paper's Example 2 (link angle, velocity, motor state). q = 0 hangs straight down.
     In strict-feedback form (what dosc_ros.mujoco_plant.describe reads from this file):
       x1 = q, x2 = q', x3 = joint torque / I,
       f2 = -(m g l / I) sin q - (damping / I) q',  f3 = -x3 / T,  b = gear gain / (I T). -->
<mujoco model="one_link_arm">
  <compiler angle="radian" autolimits="true"/>
  <!-- RK4: MuJoCo's most accurate explicit integrator; the plant steps dt / substeps. -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="1.0" armature="0.03"/>
      <!-- 1 kg, centre of mass 1 m below the hinge: m g l = 9.81 N m, I = 1 + 0.02 + 0.03 -->
      <inertial pos="0 0 -1" mass="1" diaginertia="0.02 0.02 0.002"/>
      <geom type="capsule" fromto="0 0 0 0 0 -1" size="0.03" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <!-- a' = (ctrl - a) / T with T = dynprm[0] = 2 s; torque = gear * gainprm[0] * a -->
    <general name="motor" joint="shoulder" dyntype="filter" dynprm="2" gaintype="fixed"
             gainprm="2" biastype="none" gear="1"/>
  </actuator>
</mujoco>
