# A MuJoCo model as the plant (docs/mujoco.md): the one-link arm of
# config/models/one_link_arm.xml (Example 2's structure: angle, velocity, motor state),
# driven by the paper's method at a short delay, tau = 0.02 s (Example 2's delay margin with
# the paper's gains is 0.03 s). The controller is the paper's, with Example 2's gains; it
# uses no model. The numbers marked "describe()" are what dosc_ros.mujoco_plant.describe
# reads from the MJCF (test_mujoco_plant.py checks they still agree).
# Offline: `dosc-ros bench mujoco`; ROS 2: `mujoco_plant_node --ros-args --params-file` this.
/**:
  ros__parameters:
    plant: dosc_ros.mujoco_plant:one_link_arm   # the plant factory (module:attribute)
    plant_interface: joint_state                # JointState + forward command (CONTRACT A)
    mujoco:
      model: config/models/one_link_arm.xml     # relative: the cwd, then the package's folder
      joint: shoulder
    joint_state:
      joint: shoulder
      fields: [position, velocity, effort]
      scales: [1.0, 1.0, 0.9523809523809523]    # describe(): x3 = effort / I, I = 1.05
    n: 3
    dt: 0.001
    duration: 30.0
    tau:
      offset: 0.02
      amplitude: 0.0
      frequency: 1.0
    deadzone: {m: 2.5, b_r: 2.0, b_l: -2.0}   # Example 2's
    reference:           # y_d = 0.5 sin t
      amplitudes: [0.5]
      frequencies: [1.0]
      phases: [0.0]
/**/plant:
  ros__parameters:
    x0: [0.0, 0.0, 0.0]
    divergence_bound: 1000.0
    mujoco:
      substeps: 1
    # Example 2's d_2 = 0.2 sin 2t (a joint acceleration: qfrc_applied = I d_2) and
    # d_3 = 0.3 cos t (the motor state's rate: d_3 / b added to the control); d_1 (q' = x2
    # is kinematics) has no MuJoCo counterpart.
    disturbance:
      source: parameters
      amplitudes: [0.2, 0.3]
      frequencies: [2.0, 1.0]
      phases: [0.0, 1.5707963267948966]
      channels: [2.0, 3.0]
/**/controller:
  ros__parameters:
    method: paper
    k: [20.0, 10.0, 10.0]
    h: [8.0, 8.0, 5.0]
    g: [2.0, 2.0]
    Lambda: [0.00011, 0.00011, 0.00011]
    sigma: [1.0, 1.0, 1.0]
    p: [9.0, 9.0, 9.0]
    l: [18.0, 18.0, 18.0]
    eps: [0.015, 0.01]
    W0: 0.01
    rbf:
      centres: [-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
      width: 1.0
    sigma_placement: outside
    omega_init: zero
