# Monte Carlo campaign on the shipped envelope model (the whole flight envelope, all axes): the
# paper's 1-deg pitch top-hat flown through severe Dryden turbulence (MIL-F-8785C; light and
# moderate are zero at this vehicle's 25 km), every fin biased independently (the envelope model
# takes it: each fin may move +-5 deg about trim), over dispersed vehicles (mass, pitch inertia,
# CG, pitching-moment and normal-force coefficients). State dispersions are offsets about trim in the units
# given (deg, deg/s converted to SI at load). Each run's turbulence comes from its own seed
# (run_seeds(seed, run)): the same gusts in any batch, on any worker, and offline.
model: envelope            # default | envelope | paper | a path
dynamics: rom              # rom | reference
runs: 1000
seed: 2027
sampling: lhs              # lhs | random
step_rate_hz: 1000         # RK4, as the sim node steps
decimation: 10             # time series kept every 10 ms
maneuver: {type: tophat, amplitude_deg: 1.0, start_s: 0.5, width_s: 1.0, duration_s: 3.0}
dispersions:
  u:             {dist: normal, sigma: 2.0, unit: m/s, clip: 3}
  w:             {dist: normal, sigma: 1.0, unit: m/s, clip: 3}
  q:             {dist: normal, sigma: 0.5, unit: deg/s, clip: 3}
  theta:         {dist: normal, sigma: 0.2, unit: deg, clip: 3}
  fin_bias:      {dist: normal, sigma: 0.05, unit: deg, clip: 3}    # every fin, independently
  command_delay: {dist: uniform, min: 0.0, max: 0.02, unit: s}
  command_scale: {dist: normal, mean: 1.0, sigma: 0.1, clip: 3}
  # the vehicle (no retraining: the envelope model's exact rigid-body part and its loads)
  mass_scale:    {dist: normal, sigma: 0.02, clip: 3}              # mass factor, mean 1
  iyy_scale:     {dist: normal, sigma: 0.03, clip: 3}              # pitch inertia factor
  cg_x:          {dist: normal, sigma: 5.0, unit: mm, clip: 3}     # CG offset along the body x axis
  coeff_scale:M: {dist: normal, sigma: 0.03, clip: 3}              # pitching-moment coefficient factor
  coeff_bias:Z:  {dist: normal, sigma: 2.0e-5, clip: 3}            # normal-force coefficient bias
air:
  turbulence: severe       # none | light | moderate | severe | extreme
  gusts: ["w,3.0,150,2.0"] # a 3-m/s vertical 1-cos gust over 150 m at 2 s
  wind_ned_mps: [0.0, 10.0, 0.0]
reference_check: {runs: 0}   # e.g. {runs: 3}: fly 3 random runs on the reference plant and compare
output: campaigns/envelope
batch_size: 1000
keep_traces: 100
executor:
  type: local
  workers: 0
