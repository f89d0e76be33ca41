# How Dakua & Pati's PID loop-shaping designs (sec. 5.2, table11: phi_m = 60 deg, from the paper's
# initial guesses, both objective forms) move with the design amplitude X of N(X), which the paper does not
# state (we design at X = 0.1794, Table 2's limit cycle): study loop_shaping over a sweep of
# loop_shaping.design_X, the designs only (no multi-start, no simulation check).
# Run: fopidlab run configs/design_x_pid.yaml  ->  design_X.csv (table11's paper-start rows per X)
name: design_x_pid
description: Dakua & Pati table11 designs against the unstated design amplitude X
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
  kind: pid
  design_X: 0.1794
  wc: 1.0
  tables:
    - {name: table11, phase_margin: 60}
  objectives: [paper, flat]
  multistart: 0
  simulation_check: false
  N_F: 1000
  derivative_on: measurement
sweep:
  grid:
    loop_shaping.design_X: [0.06, 0.1, 0.1794, 0.3, 1.0]
  tables:
    design_X:
      from: table11
      where: {source: paper_start}
      columns:
        design_X: loop_shaping.design_X
        objective_form: objective_form
        init_kp: init_kp
        init_ki: init_ki
        init_kd: init_kd
        kp: kp
        ki: ki
        kd: kd
        objective: objective
        converged: converged
      digits: 6
