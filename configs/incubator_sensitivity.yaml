# Sousa & Barreto (S&B), sections VI-VII: the sensitivity of Table I to what the paper does not state --
# the incubator study of configs/incubator_pso.yaml (same loop, PSO and budget) rerun with one unstated choice
# changed at a time (`sweep.each`), S&B's Table II controller evaluated and both costs re-tuned at every point.
# Run: fopidlab run configs/incubator_sensitivity.yaml  ->  sensitivity.csv (Table I per point: S&B's Table II
#      controller and the re-tuned J_ITSE / J_RT g_best), sensitivity_gains.csv (the re-tuned gains),
#      points/<parameter=...,value=...>/ (each point's whole incubator study); --quick: a 2 x 4 x 3 budget.
# The choices and their defaults: configs/incubator_pso.yaml and docs/reproduction.md, "Sousa & Barreto".
# The tuning seeds are the run keys of incubator_sensitivity (the same at every point: common random numbers).
name: incubator_sensitivity
description: S&B Table I against each choice the paper does not state, one at a time (re-tuned)
study: incubator
plant:
  type: arx              # S&B eq. 30 (Ts = 1000 s), simulated as its exact continuous ZOH equivalent (eq. 31)
  a: [1.0, -1.5483, 0.5580]
  b: [0.0044, 0.0455, -0.0474]
  ts: 1000.0
controller:
  type: discrete_fopid   # kp ... mu are tuned; the rest is fixed
  T: 100.0
  M: 5
  wc: 0.0022266
  u_min: 0.0
  u_max: 255.0
  adc_step: 0.1
  decimals: 6
simulation:
  reference: step
  amplitude: 36.1
  initial_output: 1.0
  t_final: 20000.0
  dt: 10.0
incubator:
  optimizer: {PSO: {w: 0.3, w_final: 0.01, c1: 1.2, c2: 1.0, v_max_frac: null}}
  agents: 10
  iterations: 20
  realizations: 20
  costs: [JITSE, {JRT: {r: -0.2}}]
  bounds: {kp: [0, 0.1], ki: [0, 0.1], kd: [0, 0.1], lam: [0, 1], mu: [0, 1]}
  spec_origin: zero
  spec_final: reference
  quick: {realizations: 2, agents: 4, iterations: 3}
sweep:
  each:                              # one at a time, every other choice as above
    simulation.initial_output: [0.0, 0.5, 1.0, 1.5, 2.0, 5.0, 10.0, 25.0]
    controller.u_max: [200.0, 240.0, 255.0, 270.0, 300.0, 1000.0]
    controller.adc_step: [null, 0.01, 0.0625, 0.1, 0.25, 0.5]
    controller.decimals: [null, 6, 3]
    simulation.t_final: [15000.0, 20000.0, 30000.0, 50000.0]
    controller.wc: [null, 0.0022266]
    incubator.spec_final: [reference, last]
    incubator.spec_origin: [zero, initial]
  tables:
    sensitivity:                     # S&B Table I at every point
      from: tableI
      columns:
        parameter: parameter
        value: value
        controller: cost
        rise_time: rise_time
        settling_time: settling_time
        overshoot_pct: overshoot_pct
        steady_state_error: steady_state_error
        J_JITSE: J_JITSE
        J_JRT: J_JRT
    sensitivity_gains:               # S&B Table II at every point (the re-tuned g_best)
      from: tableII
      columns:
        parameter: parameter
        value: value
        controller: cost
        kp: kp
        ki: ki
        kd: kd
        lam: lam
        mu: mu
        best_cost: best_cost
