# A linear sine sweep 0.5 -> 10 Hz over 8 s, 0.25 deg on every fin, from t = 0.5 s (run 9 s).
# The bending modes are estimates (plant-notes: 25-40 Hz); raise f1_hz to excite them.
maneuver: {type: sweep, amplitude_deg: 0.25, start_s: 0.5, sweep_s: 8.0, f0_hz: 0.5, f1_hz: 10.0,
           sweep: linear, duration_s: 9.0}
rate_hz: 200.0
base: trim
time_source: sim
