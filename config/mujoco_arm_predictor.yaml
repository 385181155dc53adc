# A MuJoCo model as the plant (docs/mujoco.md): the one-link arm of
# config/models/one_link_arm.xml, driven by the predictor method (docs/predictor.md) at
# tau = 1 s, with Example 2's predictor settings (config/predictor_example2.yaml) and the
# arm's declared basis: F_2 ~ 1, sin x1, x2; F_3 ~ 1, x3 (the physics, not its constants). The numbers marked "describe()" are what dosc_ros.mujoco_plant.describe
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
      offset: 1.0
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
    method: predictor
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
    state_queue_depth: 100
    predictor:
      k: [3.0, 3.0, 3.0]
      eps: [0.02, 0.02]
      b: 0.9523809523809523        # describe(): b = gear gain / (I T) = 2 / (1.05 * 2)
      basis: declared              # describe()'s basis (dosc_ros.mujoco_plant.describe)
      observer_gain: 20.0
      rls_gamma: 1.0
      rls_forgetting: 0.05
      rls_initial_covariance: 100.0
      max_step: 0.002
      disturbance_model: ar
      ar_order: 6
      ar_window: 10.0
      ar_sample_period: 0.1
      ar_refit_period: 0.1
      ar_ridge: 1.0e-8
      ar_backtest_origins: 20
      ar_lag_correction: true
      ar_blend_time: 1.0
      applied_input: committed     # JointState carries no applied torque
      identification: true         # 6 s open-loop multisine (the damped arm is stable)
      identification_time: 6.0
      identification_amplitude: 2.0
      identification_frequencies: [1.1, 2.3, 3.7]
      plant_open_loop_stable: true
