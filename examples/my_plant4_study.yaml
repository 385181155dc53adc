# The flexible-joint arm of my_plant4.py under the predictor (its declared basis) at
# tau = 0.02 s, with the joint stiffness term c = k / I drawn within +-10 % of nominal.
# Run from examples/:  dosc-ros study my_plant4_study.yaml --out results/arm4/study
name: arm4-stiffness
base: {config: my_plant4.yaml}
methods: [predictor]
duration: 12
threshold: 0.05
grid:
  tau: [0.02]
random:
  samples: 3
  seed: 4
  parameters:
    plant_coefficients[c]: {distribution: uniform, low: -0.1, high: 0.1, mode: relative}
