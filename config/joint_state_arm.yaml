# Your own ROS 2 plant node (docs/own-plant.md): examples/joint_state_plant.py, a
# one-link arm with a first-order motor, as sensor_msgs/JointState in, forward commands out.
# `dosc-ros run --config config/joint_state_arm.yaml --nodes actuator,controller`.
/**:
  ros__parameters:
    plant_interface: joint_state   # the plant is yours: JointState in, forward commands out
    n: 3
    dt: 0.01             # sample period (s): the plant's -p dt:=0.01
    duration: 10.0       # simulated seconds of a run
    tau: {offset: 0.05, amplitude: 0.0, frequency: 1.0}
    deadzone: {m: 1.0, b_r: 0.1, b_l: -0.1}
/**/controller:
  ros__parameters:
    joint_state:
      joint: arm                             # the joint of the message that is read
      fields: [position, velocity, effort]   # x1, x2, x3
      scales: [1.0, 1.0, 2.0]                # x3 = effort / J, J = 0.5 kg m^2
    reference:           # y_d = 0.5 sin t + 0.5 cos 0.5t
      amplitudes: [0.5, 0.5]
      frequencies: [1.0, 0.5]
      phases: [0.0, 1.5707963267948966]
    method: paper
    eps: [0.05, 0.05]    # DSC filter time constants: slower than the examples' at dt = 10 ms
