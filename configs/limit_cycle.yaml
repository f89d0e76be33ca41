# Dakua & Pati (2024), section 4 (Tables 2-4, Figs. 4-12): limit cycles of the Fig. 1 loop (DC servo eq. 21,
# backlash k = 1, no controller) by three independent methods -- the analytical harmonic balance
# 1 + N(X) G(jw) = 0 (eqs. 25-27, exact delay, a global search with Loeb's stability criterion), the
# graphical polyline intersection with X from the gain condition (eqs. 35-39) and the simulated zero-input
# response from y(0) = 1 -- at every dead time L in {0.01, 0.1, 0.5} s x backlash H in {0.005, 0.05, 0.25}:
# `fopidlab analyze` over a sweep. Table 2 is the point L = 0.01 s, H = 0.05; Table 3 the row H = 0.05;
# Table 4 the column L = 0.01 s, each beside the paper's value (fopidlab/reference/dakua_pati_tables.json).
# The quench by the paper's controllers (section 5, Fig. 25) is configs/quench.yaml.
# Run: fopidlab run configs/limit_cycle.yaml  ->  table02.csv, table03.csv, table04.csv, cycles.csv,
#      overview.csv, limit_cycles.csv, ..., points/<coordinates>/ (each point's analysis and figures)
name: limit_cycle
description: Describing-function limit cycles (Tables 2-4) of the Fig. 1 loop over delay x backlash
study: analyze
plant:
  type: dc_motor      # Table 1 defaults (B = 0.0225, the value eq. 21 used)
  delay: 0.01
nonlinearity:
  type: backlash
  H: 0.05
  k: 1
controller:
  type: none          # Fig. 1: unity feedback
simulation:
  reference: zero
  initial_output: 1.0
  dt: 1.0e-3          # converged: dt = 5e-3 gives the same cycle to ~1e-7
  t_final: 1000       # the step responses of Figs. 6, 9, 12
analyze:
  # Search box of the analytical and graphical methods. X in units of H (N = 0 for X <= H). Frequencies
  # below 1e-4 rad/s (periods above 17 h, below the Oustaloup band's 1e-3 rad/s) are left out: there the
  # Nyquist curve's low-frequency asymptote meets the far tail of the locus at X/H - 1 ~ 1e-6, a
  # describing-function artefact of the X -> H+ limit, not an oscillation a simulation could show.
  X_range_over: [1.000000001, 1000]
  w_range: [1.0e-4, 1.0e+4]
  n_X: 2000
  n_w: 6000
  graphical: true
  zero_input_t_final: 1500   # the Fig. 1 cycle needs ~500 s to settle from y(0) = 1
  settle_fraction: 0.6667    # measure on the last third, [1000, 1500] s
  disturbance: false
sweep:
  grid:
    plant.delay: [0.01, 0.1, 0.5]           # Table 3 [s]
    nonlinearity.H: [0.005, 0.05, 0.25]     # Table 4
  tables:
    table02:
      from: cycles
      where: {plant.delay: 0.01, nonlinearity.H: 0.05}
      columns: {method: method, amplitude: amplitude, frequency_rad_s: frequency_rad_s}
      reference: {file: fopidlab/reference/dakua_pati_tables.json, table: table02, match: [method],
                  values: [amplitude, frequency_rad_s]}
    table03:
      from: cycles
      where: {nonlinearity.H: 0.05}
      columns: {delay_s: plant.delay, method: method, amplitude: amplitude, frequency_rad_s: frequency_rad_s}
      reference: {file: fopidlab/reference/dakua_pati_tables.json, table: table03, match: [delay_s],
                  values: [amplitude, frequency_rad_s]}
    table04:
      from: cycles
      where: {plant.delay: 0.01}
      columns: {H: nonlinearity.H, method: method, amplitude: amplitude, frequency_rad_s: frequency_rad_s}
      reference: {file: fopidlab/reference/dakua_pati_tables.json, table: table04, match: [H],
                  values: [amplitude, frequency_rad_s]}
