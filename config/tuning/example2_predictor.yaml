# Best-tuned comparison: the predictor (config/predictor_example2.yaml) on Example 2, its
# DSC gains, filter time constants, observer gain and RLS gain scaled by a factor each (one
# decade either side, log scale). The delay: --tau T.
# Run:  dosc-ros tune config/tuning/example2_predictor.yaml --tau 0.5 --trials 12 --out DIR
name: example2-predictor
base: {config: ../predictor_example2.yaml}
method: predictor
duration: 30
parameters:
  predictor.k: {low: 0.1, high: 10, log: true, mode: scale}
  predictor.eps: {low: 0.1, high: 10, log: true, mode: scale}
  predictor.observer_gain: {low: 0.1, high: 10, log: true, mode: scale}
  predictor.rls_gamma: {low: 0.1, high: 10, log: true, mode: scale}
sampler: {name: tpe, seed: 1, startup_trials: 4}
trials: 60
batch: 2
start: nominal
