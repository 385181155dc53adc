# The order-4 flexible-joint arm of examples/my_plant4.py under the paper's method, with a
# short input delay (docs/own-plant.md). Run from examples/ (the module is found there).
/**:
  ros__parameters:
    n: 4
    plant: "my_plant4:flexible_arm"
    x0: [0.5, 0.0, 0.0, 0.0]
    duration: 20.0
    tau: {offset: 0.02}
    omega_init: alpha
    # The paper's method: one entry per step (n = 4), eps and g one fewer.
    k: [5.0, 5.0, 5.0, 5.0]
    h: [2.0, 4.0, 3.0, 3.0]
    g: [1.0, 1.0, 1.0]
    Lambda: [0.01, 0.02, 0.01, 0.01]
    sigma: [5.0, 8.0, 15.0, 15.0]
    p: [8.0, 10.0, 15.0, 15.0]
    l: [20.0, 20.0, 50.0, 50.0]
    eps: [0.05, 0.05, 0.05]
    # The predictor (method: predictor) with the plant's declared basis.
    predictor:
      basis: declared
      k: [3.0, 3.0, 3.0, 3.0]
      eps: [0.02, 0.02, 0.02]
