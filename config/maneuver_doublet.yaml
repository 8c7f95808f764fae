# A pitch doublet: +0.5 deg for 0.25 s then -0.5 deg for 0.25 s, from t = 0.5 s, 3-s run.
maneuver: {type: doublet, amplitude_deg: 0.5, start_s: 0.5, width_s: 0.25, duration_s: 3.0}
rate_hz: 100.0
base: trim
