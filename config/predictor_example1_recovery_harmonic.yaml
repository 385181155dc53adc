# Example 1 at tau = 1.5 s with the predictor's recovery mode, on an ORACLE given the true
# f only: the disturbance over the horizon is forecast from the observer's residual by a
# declared model, sums of sinusoids of Example 1's frequencies with unknown amplitudes and
# phases fitted online (disturbance_model: harmonic; docs/predictor.md, section 4, "A
# declared disturbance model"). It differs from config/predictor_example1_recovery.yaml
# (the true d) only in oracle_disturbance, the observer's start-up gain, the disturbance
# model and the model filter (trapezoid: the residual is then d through the observer's
# filter, which the fit assumes). It answers whether the recovery law pulls the plant
# back at tau = 1.5 s with the true f and a forecast d: it does, and tracks (30 s: 0.0038
# over the last 10 s; docs/predictor_results.md, "A declared disturbance model"). ROS 2
# parameter file / `dosc-ros simulate --config ...` as the others; about 80 ms of CPU per
# sample (40 min for 30 s).
/**:
  ros__parameters:
    plant: example1          # the plant model (the controller reads it only for the oracle bound)
    n: 3
    dt: 0.001            # sample period (s)
    duration: 30.0       # simulated seconds of a run
    tau:                 # tau(t) = offset + amplitude * sin(frequency * t)
      offset: 1.5
      amplitude: 0.0
      frequency: 1.0
    deadzone: {m: 1.0, b_r: 2.0, b_l: -2.0}
    reference:           # y_d = 0.5 sin t + 0.5 cos 0.5t
      amplitudes: [0.5, 0.5]
      frequencies: [1.0, 0.5]
      phases: [0.0, 1.5707963267948966]
/**/plant:
  ros__parameters:
    x0: [0.5, 0.0, 0.0]
    divergence_bound: 1000.0
    plant_substeps: 25       # 40 us RK4 steps: the recovery holds x3 near -11, exp(-x3) stiff
    # The plant's disturbances d_i(t). source: plant uses the registered plant's own (the
    # paper's: d1 = 0.5 cos t, d2 = sin 0.5t, d3 = sin 0.2t + 0.5 cos 0.1t); source:
    # parameters uses the terms below, d_i = sum of a sin(w t + phase) over the terms of
    # channel i (here the paper's values, written out).
    disturbance:
      source: plant
      amplitudes: [0.5, 1.0, 1.0, 0.5]
      frequencies: [1.0, 0.5, 0.2, 0.1]
      phases: [1.5707963267948966, 0.0, 0.0, 1.5707963267948966]
      channels: [1.0, 2.0, 3.0, 3.0]   # doubles: a ROS 2 array has one type
/**/controller:
  ros__parameters:
    method: predictor-true-f     # an oracle (the true f), not an admissible controller
    k: [20.0, 30.0, 40.0]
    h: [2.0, 4.0, 3.0]
    g: [1.0, 1.0]
    Lambda: [0.01, 0.02, 0.01]
    sigma: [5.0, 8.0, 15.0]
    p: [8.0, 10.0, 15.0]
    l: [20.0, 20.0, 50.0]
    eps: [0.015, 0.01]
    W0: 0.1
    rbf:
      centres: [-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
      width: 1.0
    sigma_placement: outside   # [reading] see algorithm.md
    omega_init: zero           # [reading] omega(0) = 0 as the paper simulated
    # Real time: answer every plant state in order, up to 100 behind. The long delays this
    # method is for release each command much later, so a late command still counts.
    state_queue_depth: 100
    # --- predictor method (docs/predictor.md; dosc_ros/core/predictor.py) ---
    predictor:
      k: [3.0, 3.0, 3.0]           # DSC surface gains on the prediction
      eps: [0.02, 0.02]            # DSC filter time constants (s, arrival time)
      b: 1.0                       # the plant's input gain, known to the controller
      observer_gain: 20.0          # l of the lumped-term observer and regressor filter (1/s)
      rls_gamma: 1.0
      rls_forgetting: 0.2          # beta (1/s)
      rls_initial_covariance: 100.0
      max_step: 0.001              # prediction step = the sample period: at 2 ms a
                                   # sample-to-sample alternation of v grew after the recovery
      oracle_disturbance: estimate  # the observer's residual, held or forecast
      observer_startup_gain: 500.0  # l over the first 50 ms (l dt = 0.5)
      observer_startup_time: 0.05
      prediction_integrator: rosenbrock   # ROS2: stable where exp(-x3) is stiff
      recovery_torque_bound: 50000.0      # U of the recovery mode (0: off)
      recovery_region: 1.0                # r: recovery while |P_i - a_(i-1)| > r, back inside r/2
      disturbance_model: harmonic  # the residual fitted by a declared sum of sinusoids
      harmonic_frequencies: [1.0, 0.5, 0.2, 0.1]   # rad/s (Example 1's, the defaults)
      harmonic_channels: [1.0, 2.0, 3.0, 3.0]      # the channel of each frequency
      harmonic_gate: 0.1           # samples off the fit by more are left out (stiff steps)
      model_filter: trapezoid      # f(x) through the observer's filter as F_hat moves
      ar_blend_time: 1.0           # (unused by the harmonic model; as in the other files)
      applied_input: measured      # observer input: the torque on plant/state (or committed)
      identification: false        # refused: example1 is not open-loop stable
      plant_open_loop_stable: false
