# Robust tuning over a plant family (issue 20 item 4): a FOPID for the process plant
# 1.5 e^{-Ls} / ((8s + 1)(3s + 1)) whose dead time L lies in [1.5, 2.5] s and whose gain is +-30 % off the
# nominal 1.5, tuned for the WORST step IAE over a 3 x 3 grid of the family, closed-loop stability required on
# every member; beside it the same search on the nominal plant alone (box f_nominal). The study
# checks both controllers on a dense 7 x 7 grid of the family (family.csv) and prints their worst cases and by
# how much the robust one is lower; constraints.csv checks every constraint of the best controller on every
# member independently (scalar loop_margins and a fresh simulation).
# Run: fopidlab run configs/robust_fopid.yaml  ->  results.csv, family.csv, constraints.csv, best/f_IAE.yaml
name: robust_fopid
description: FOPID tuned for the worst IAE over delay x gain, beside the nominal-tuned FOPID
study: tuning
plant:
  type: transfer_function
  num: [1.5]
  den: [24, 11, 1]
  delay: 2.0
controller:
  type: fopid
  N_F: 10
  derivative_on: measurement
  approximation: {method: oustaloup, N: 3, band: [1.0e-3, 1.0e+2]}
simulation:
  t_final: 120
  dt: 0.02
tuning:
  optimizers: [PSO]
  costs: [IAE]
  repeats: 2
  agents: 30
  iterations: 50
  bounds:
    f: {kp: [0, 3], ki: [0, 0.5], kd: [0, 6], lam: [0.7, 1.2], mu: [0.3, 1]}
  constraints:
    Ms: {max: 4.0}    # loose: what it adds is the Nyquist stability requirement on every member
  family:
    parameters:
      plant.delay: [1.5, 2.5]
      plant.gain: [0.7, 1.3]
    sampling: grid
    points: 3
    aggregate: worst
    nominal: true
    check_points: 7
  quick: {repeats: 1, agents: 6, iterations: 3, t_final: 120}
