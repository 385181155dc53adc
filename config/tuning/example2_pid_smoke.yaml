# A small gain search, run end to end by test/test_tune.py (kill, resume, reproduce the best):
# the PID baseline on Example 2 at tau = 0.1 s, 12 s runs, three gains on log scales.
# Run:  dosc-ros tune config/tuning/example2_pid_smoke.yaml --out results/tune/pid-smoke
name: example2-pid-smoke
base: {example: 2}
method: pid
duration: 12
scenarios:
  - {tau: 0.1}
parameters:
  pid.p: {low: 0.1, high: 1000, log: true}
  pid.i: {low: 0.001, high: 1000, log: true}
  pid.d: {low: 0.001, high: 100, log: true}
sampler: {name: tpe, seed: 7}
trials: 12
batch: 2
start: nominal
