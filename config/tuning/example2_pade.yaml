# Best-tuned comparison: the Padé comparator on Example 2, every gain array scaled by a
# factor (one decade either side of its defaults, log scale). The delay: --tau T.
# Run:  dosc-ros tune config/tuning/example2_pade.yaml --tau 0.5 --trials 12 --out DIR
name: example2-pade
base: {example: 2}
method: pade
duration: 30
parameters:
  pade.k: {low: 0.1, high: 10, log: true, mode: scale}
  pade.k_last: {low: 0.1, high: 10, log: true, mode: scale}
  pade.Lambda: {low: 0.1, high: 10, log: true, mode: scale}
  pade.sigma: {low: 0.1, high: 10, log: true, mode: scale}
  pade.c: {low: 0.1, high: 10, log: true, mode: scale}
  pade.l: {low: 0.1, high: 10, log: true, mode: scale}
  pade.beta: {low: 0.1, high: 10, log: true, mode: scale}
  pade.beta_last: {low: 0.1, high: 10, log: true, mode: scale}
sampler: {name: tpe, seed: 1, startup_trials: 4}
trials: 60
batch: 2
start: nominal
