# The paper's manoeuvre (Klock & Cesnik 2017, Figure 8): all four fins +1 deg above trim for 1 s
# inside a 3-s run. The paper gives no onset time; this starts it at t = 0.5 s (on for [0.5, 1.5) s).
# maneuver_node --config config/maneuver_paper.yaml
maneuver:
  type: tophat
  amplitude_deg: 1.0        # one value for every fin, or [fin1, fin2, fin3, fin4]
  start_s: 0.5
  width_s: 1.0
  duration_s: 3.0
rate_hz: 100.0              # commands per second
base: trim                  # trim | zero | [deg, deg, deg, deg]
topic: fin_cmd              # fin_cmd (Float64MultiArray) | fin_cmd_joint (JointState)
time_source: wall           # wall (steady clock) | sim (follow /clock)
wait_s: 30.0                # wait this long for sim_node to subscribe
