# Multi-objective tuning (issue 20 item 5): the trade-off between performance (step IAE), control effort
# (TV_u, the total variation of the controller output) and robustness (Ms) of a PID on the process plant
# 1.5 e^{-2s} / ((8s + 1)(3s + 1)) behind an actuator saturating at +-1.5: NSGA-II, 3 repeats seeded by
# their run keys, closed-loop stability required (the Ms objective implies nothing; the constraint does).
# Outputs: pareto.csv (each repeat's front, the merged non-dominated front flagged), hypervolume.csv (per
# repeat in the merged front's normalisation, with mean/std/min/max), figures/pareto_pid.png and
# best/pid_knee.yaml, best/pid_IAE.yaml, best/pid_TV_u.yaml, best/pid_Ms.yaml.
# Run: fopidlab run configs/pareto_saturation.yaml
name: pareto_saturation
description: IAE vs TV_u vs Ms Pareto front of a PID behind a saturation (NSGA-II)
study: tuning
plant:
  type: transfer_function
  num: [1.5]
  den: [24, 11, 1]
  delay: 2.0
nonlinearity:
  type: saturation
  limit: 1.5
controller:
  type: pid
  N_F: 10
simulation:
  t_final: 100
  dt: 0.02
tuning:
  optimizers: [NSGA2]
  objectives: [IAE, TV_u, Ms]
  repeats: 3
  agents: 40
  iterations: 30
  bounds:
    pid: {kp: [0, 4], ki: [0, 0.5], kd: [0, 8]}
  constraints:
    Ms: {max: 3.0}
  quick: {repeats: 2, agents: 8, iterations: 3, t_final: 100}
