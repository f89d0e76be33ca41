# Dakua & Pati (2024), section 6 (Figs. 26-29): the four selected controllers (eqs. 58, 59, 71, 81) in the
# Fig. 13 loop for every delay L in {0.01, 0.1, 0.5} s x backlash H in {0.005, 0.05, 0.25}: `fopidlab analyze`
# over a sweep -- zero-input residual oscillation from y(0) = 1, describing-function cycles (exact s^alpha),
# step IAE and settling time, and the linear loop's (backlash removed) gain/phase/delay margins and M_s with
# the exact delay. The loops as the papers README found them: PID with the derivative on the measurement,
# FOPID with the derivative on the error, N_F = 1000, FOPID simulated by Oustaloup N = 5 on [1e-3, 1e3].
# Run: fopidlab run configs/robustness.yaml  ->  robustness.csv (and overview.csv, the same rows with every
#      column), points/<coordinates>/ (each point's analysis and figures)
name: robustness
description: Dakua & Pati sec. 6 (Figs. 26-29), robustness of the selected controllers to delay and backlash
study: analyze
plant:
  type: dc_motor
  delay: 0.01
nonlinearity:
  type: backlash
  H: 0.05
  k: 1
controller:
  type: none          # swept: the four controllers below
simulation:
  dt: 1.0e-3
  initial_output: 1.0 # the zero-input response starts from y(0) = 1
analyze:
  X_range_over: [1.000000001, 1000]   # X in units of H
  w_range: [1.0e-4, 1.0e+4]
  n_X: 500
  n_w: 2000
  zero_input_t_final: 300
  settle_fraction: 0.5
  step_t_final: 60
  disturbance: false
sweep:
  grid:
    controller:
      - {type: pid, kp: 72.69, ki: 0.0, kd: 74.997, N_F: 1000, derivative_on: measurement}
      - {type: fopid, kp: 3.8581, ki: 0.6937, lam: 0.0058, kd: 75.0, mu: 0.9998, N_F: 1000,
         derivative_on: error, approximation: {method: oustaloup, N: 5, band: [1.0e-3, 1.0e+3]}}
      - {type: pid, kp: 56.3399, ki: 0.0050, kd: 74.9992, N_F: 1000, derivative_on: measurement}
      - {type: fopid, kp: 3.8273, ki: 0.7578, lam: 0.0001, kd: 73.9489, mu: 0.9998, N_F: 1000,
         derivative_on: error, approximation: {method: oustaloup, N: 5, band: [1.0e-3, 1.0e+3]}}
    plant.delay: [0.01, 0.1, 0.5]
    nonlinearity.H: [0.005, 0.05, 0.25]
  names:
    controller: ["PID eq. 58", "FOPID eq. 59", "PID eq. 71", "FOPID eq. 81"]
  tables:
    robustness:
      from: overview
      digits: 6
      columns:
        controller: controller
        delay_s: plant.delay
        H: nonlinearity.H
        residual_oscillation: residual_oscillation
        oscillating: oscillating
        df_cycles: df_cycles
        df_stable_cycles: df_stable_cycles
        df_X: df_X
        IAE: IAE
        settling_time_s: settling_time_s
        linear_gain_margin_dB: linear_gain_margin_db
        linear_phase_margin_deg: linear_phase_margin_deg
        linear_wc: linear_gain_crossover_rad_s
        linear_delay_margin_s: linear_delay_margin_s
        linear_Ms: linear_Ms
