# Dakua & Pati (2024), section 5 (Fig. 25): does each of the paper's controllers quench the Fig. 1 limit
# cycle? `fopidlab analyze` of the Fig. 13 loop (controller -> backlash H = 0.05 -> DC servo, L = 0.01 s) over
# the four controllers: the describing-function cycles of C(jw) G(jw) with the exact s^alpha and with the
# Oustaloup realization the simulator runs, the linear margins, and the zero-input response from y(0) = 1
# (the residual oscillation). The loops as the papers README's reading of Tables 7 and 10 found them: PID with
# the derivative on the measurement, FOPID with the derivative on the error, N_F = 1000 (eqs. 83/85).
# Run: fopidlab run configs/quench.yaml  ->  quench.csv, limit_cycles.csv (every predicted cycle of every
#      controller and realization), overview.csv, points/controller=<name>/ (each loop's analysis, figures)
name: quench
description: Dakua & Pati sec. 5 (Fig. 25), the limit cycle with the paper's PID and FOPID controllers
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
  reference: zero
  initial_output: 1.0
  dt: 1.0e-3
  t_final: 60         # the step responses
analyze:
  X_range_over: [1.000000001, 1000]   # X in units of H
  w_range: [1.0e-4, 1.0e+4]
  n_X: 2000
  n_w: 6000
  zero_input_t_final: 1500
  settle_fraction: 0.6667
sweep:
  zip:
    controller:
      - {type: pid, kp: 72.69, ki: 0.0, kd: 74.997, N_F: 1000, derivative_on: measurement}
      - {type: pid, kp: 56.3399, ki: 0.0050, kd: 74.9992, N_F: 1000, derivative_on: measurement}
      - {type: fopid, kp: 3.8581, ki: 0.6937, lam: 0.0058, kd: 75.0, mu: 0.9998, N_F: 1000,
         derivative_on: error, approximation: {method: oustaloup, N: 5, band: [1.0e-3, 1.0e+3]}}
      - {type: fopid, kp: 3.8273, ki: 0.7578, lam: 0.0001, kd: 73.9489, mu: 0.9998, N_F: 1000,
         derivative_on: error, approximation: {method: oustaloup, N: 5, band: [1.0e-3, 1.0e+3]}}
  names:
    controller: ["PID eq. 58", "PID eq. 71", "FOPID eq. 59", "FOPID eq. 81"]
  tables:
    quench:
      from: overview
      columns:
        controller: controller
        predicted_cycles: df_cycles
        predicted_stable_cycles: df_stable_cycles
        predicted_X: df_X
        predicted_w_rad_s: df_w_rad_s
        sim_oscillating: oscillating
        sim_u_amplitude: sim_amplitude
        sim_frequency_rad_s: sim_frequency_rad_s
        sim_residual_oscillation: residual_oscillation
        phase_margin_deg: linear_phase_margin_deg
