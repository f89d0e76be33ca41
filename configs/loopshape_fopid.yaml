# Dakua & Pati (2024), section 5.2.2, eqs. 60-64 and 72-81, Tables 14-16: FOPID loop shaping of
# T(jw) = G(jw) C(jw) N(X) (plant eq. 21 with the exact delay, backlash H = 0.05, exact s^alpha) with
# w_c = 1 rad/s, phi_m = 60, 65, 70 deg, A_N = -10 dB at w_t = 10 rad/s, B_D = -20 dB at w_s = 0.001 rad/s,
# K_P, K_I, K_D in [0, 75], lambda, mu in [0, 1]. Design amplitude X = 0.1794 (Table 2; not stated by the paper).
# Run: fopidlab run configs/loopshape_fopid.yaml  ->  table14.csv, table15.csv, table16.csv
name: loopshape_fopid
description: Dakua & Pati Tables 14-16, FOPID loop shaping (eqs. 60-64) at design amplitude X = 0.1794
study: loop_shaping
plant:
  type: dc_motor
  delay: 0.01
nonlinearity:
  type: backlash
  H: 0.05
  k: 1
controller:
  type: none
simulation:
  dt: 1.0e-3
loop_shaping:
  kind: fopid
  design_X: 0.1794
  wc: 1.0
  A_N_dB: -10
  w_t: 10
  B_D_dB: -20
  w_s: 0.001
  tables:
    - {name: table14, phase_margin: 60}
    - {name: table15, phase_margin: 65}
    - {name: table16, phase_margin: 70}
  objectives: [paper, flat]
  multistart: 20
  seed: 1
  N_F: 1000
  derivative_on: error        # the paper's FOPID loop (papers README, Table 10)
  zero_input_t_final: 300
  step_t_final: 60
  dt: 1.0e-3
