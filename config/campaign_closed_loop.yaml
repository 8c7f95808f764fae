# Closed-loop Monte Carlo campaign on the shipped envelope model: the autopilot (control/autopilot.py,
# gains designed from the model at its trim, as autopilot_node designs them) flies a pitch step and a
# roll step through severe Dryden turbulence, on dispersed vehicles, with a noisy, biased gyro in
# its rate feedback. Each run's turbulence and gyro errors come from its own seeds
# (run_seeds(seed, run) and run_seeds(seed, run, stream=1)); the realised gyro biases join the
# sensitivity as imu:gyro_bias_x|y|z. Run it:  monte_carlo config/campaign_closed_loop.yaml
model: envelope
dynamics: rom
runs: 1000
seed: 2028
sampling: lhs
step_rate_hz: 1000
decimation: 10
closed_loop:
  steps: ["theta,0.5,none,2.0", "phi,1.0,2.5,5.0"]   # 'axis,t_on_s,t_off_s,amplitude_deg'
  duration_s: 4.0
  control_every: 5           # 200 Hz at 1 kHz, as demo_closed_loop
  rate_source: imu           # p, q, r from the gyro (odometry: the truth)
  fin_limit_deg: 4.8         # the autopilot's clip about trim, inside the envelope's +-5 deg with room
                             # for the fin biases below (they add to its commands)
sensors:
  imu:                       # sim_node's imu_* errors (SI; one number or [x, y, z], message axes)
    gyro_noise_density: 1.0e-4      # rad/s/sqrt(Hz)
    gyro_bias_sigma: 1.0e-3         # rad/s, drawn per run
    gyro_bias_walk: 1.0e-5          # rad/s^2/sqrt(Hz)
    gyro_scale_factor: [0.002, 0.002, 0.002]
dispersions:
  w:             {dist: normal, sigma: 1.0, unit: m/s, clip: 3}
  fin_bias:      {dist: normal, sigma: 0.05, unit: deg, clip: 3}
  mass_scale:    {dist: normal, sigma: 0.02, clip: 3}
  iyy_scale:     {dist: normal, sigma: 0.03, clip: 3}
  ixx_scale:     {dist: normal, sigma: 0.03, clip: 3}
  cg_x:          {dist: normal, sigma: 5.0, unit: mm, clip: 3}
  coeff_scale:M: {dist: normal, sigma: 0.03, clip: 3}
  coeff_scale:L: {dist: normal, sigma: 0.05, clip: 3}
air:
  turbulence: severe
reference_check: {runs: 0}   # e.g. {runs: 3}
output: campaigns/closed_loop
batch_size: 1000
keep_traces: 100
executor: {type: local, workers: 0}
