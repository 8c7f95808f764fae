# A 0.5-deg step on every fin at t = 0.5 s, held to the end of a 3-s run.
maneuver: {type: step, amplitude_deg: 0.5, start_s: 0.5, duration_s: 3.0}
rate_hz: 100.0
base: trim
