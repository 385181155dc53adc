# Best-tuned comparison (docs/claims.md, "Best-tuned within N trials"): the paper's method on
# Example 2, its gains scaled by a factor each (one decade either side of the paper's, log
# scale). g stays at the paper's [1, 1]: its design condition h_i > (|1 - g_i| + ...)/2 ties it
# to h, and g = 1 meets it for every h > 0. The delay is set per search: --tau T.
# Run:  dosc-ros tune config/tuning/example2_paper.yaml --tau 0.5 --trials 12 --out DIR
name: example2-paper
base: {example: 2}
method: paper
duration: 30
parameters:
  k: {low: 0.1, high: 10, log: true, mode: scale}
  h: {low: 0.1, high: 10, log: true, mode: scale}
  Lambda: {low: 0.1, high: 10, log: true, mode: scale}
  sigma: {low: 0.1, high: 10, log: true, mode: scale}
  p: {low: 0.1, high: 10, log: true, mode: scale}
  l: {low: 0.1, high: 10, log: true, mode: scale}
  eps: {low: 0.1, high: 10, log: true, mode: scale}
sampler: {name: tpe, seed: 1, startup_trials: 4}
trials: 60
batch: 2
start: nominal
