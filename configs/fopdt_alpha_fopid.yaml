# FOPID tuning for a FOPDT-alpha process model with actuator saturation (issue 21, docs/fractional.md):
#   G(s) = K e^{-Ls} / (T s^alpha + 1), K = 1, T = 2, alpha = 0.7, L = 0.3 s, |u| <= 1.5,
# the kind of model a step test of a diffusion process (a heated rod, an electrochemical cell) is fitted with
# (`fopidlab identify --model fopdt_alpha`). The plant is simulated as its rational realization (principal-
# sheet poles + branch-cut modes, `approximation.tol` 1e-4 on the band); the controller's powers by
# Oustaloup N = 5 on [1e-3, 1e3] rad/s. PSO and GWO for ITAE and ISE, lambda, mu in [0, 1.5].
# Run: fopidlab run configs/fopdt_alpha_fopid.yaml   (--quick: 2 repeats of 6 agents x 5 iterations, 10 s)
name: fopdt_alpha_fopid
description: FOPID tuning of a FOPDT-alpha plant (K 1, T 2, alpha 0.7, L 0.3 s) behind a saturation
study: tuning
plant:
  type: fopdt_alpha
  K: 1.0
  T: 2.0
  alpha: 0.7
  delay: 0.3
  approximation: {tol: 1.0e-4}
nonlinearity:
  type: saturation
  limit: 1.5
controller:
  type: fopid
  N_F: 100
  derivative_on: measurement
  approximation:
    method: oustaloup
    N: 5
    band: [1.0e-3, 1.0e+3]
simulation:
  reference: step
  amplitude: 1.0
  t_final: 30
  dt: 1.0e-2
tuning:
  optimizers: [PSO, GWO]
  costs: [ITAE, ISE]
  repeats: 5
  agents: 20
  iterations: 40
  bounds:
    lm015: {kp: [0, 10], ki: [0, 5], kd: [0, 5], lam: [0, 1.5], mu: [0, 1.5]}
  quick: {repeats: 2, agents: 6, iterations: 5, t_final: 10}
