# Best-tuned comparison: the PID baseline (control_toolbox's law) on Example 2, behind the
# same dead-zone and delay: gains over several decades (log scale), the derivative's filter
# coefficient, no integral clamp, no feed-forward. The delay: --tau T.
# Run:  dosc-ros tune config/tuning/example2_pid.yaml --tau 0.5 --trials 12 --out DIR
name: example2-pid
base: {example: 2}
method: pid
duration: 30
parameters:
  pid.p: {low: 0.01, high: 10000, log: true}
  pid.i: {low: 0.0001, high: 10000, log: true}
  pid.d: {low: 0.0001, high: 1000, log: true}
  pid.derivative_filter: {low: 0.001, high: 1, log: true}
sampler: {name: tpe, seed: 1, startup_trials: 4}
trials: 60
batch: 2
start: nominal
