# Dakua & Pati (2024), section 5.2.1, eqs. 60-62 and 65-71, Tables 11-13: PID loop shaping of
# T(jw) = G(jw) C(jw) N(X) (plant eq. 21 with the exact delay L = 0.01 s, backlash H = 0.05, k = 1) with
# w_c = 1 rad/s and phi_m = 60, 65, 70 deg, K_P, K_I, K_D in [0, 75]. The paper's N(X) amplitude is not
# stated: we design at X = 0.1794 (Table 2, the Fig. 1 limit cycle); configs/design_x_pid.yaml shows how it moves.
# Starts: the paper's initial guesses (fopidlab/reference/dakua_pati_loopshaping.json) plus a multi-start.
# Run: fopidlab run configs/loopshape_pid.yaml  ->  table11.csv, table12.csv, table13.csv
name: loopshape_pid
description: Dakua & Pati Tables 11-13, PID loop shaping (eqs. 60-62) at design amplitude X = 0.1794
study: loop_shaping
plant:
  type: dc_motor
  delay: 0.01
nonlinearity:
  type: backlash
  H: 0.05
  k: 1
controller:
  type: none           # the study builds its own controllers
simulation:
  dt: 1.0e-3
loop_shaping:
  kind: pid
  design_X: 0.1794
  wc: 1.0
  tables:
    - {name: table11, phase_margin: 60}
    - {name: table12, phase_margin: 65}
    - {name: table13, phase_margin: 70}
  objectives: [paper, flat]   # paper: minimize eq. 70 (= -dArgT/dw); flat: minimize (dArgT/dw)^2 (eq. 62)
  multistart: 20
  seed: 1
  N_F: 1000
  derivative_on: measurement  # the paper's PID loop (papers README, Table 7)
  zero_input_t_final: 300
  step_t_final: 60
  dt: 1.0e-3
