# sim_node parameters (ros2 run hsv_rom_sim sim_node --ros-args --params-file config/sim.yaml).
# Generated from hsv_rom_sim/sim/config.py (PARAMETERS); a test keeps the two equal.
# '/**:' applies the file to any node name (-r __node:=sim_rom) and namespace.
# Units: SI, degrees only where a name says _deg. Override single states of the trim with
#   initial_state: {q: 0.01, theta: 0.09}   (SI: m, m/s, rad, rad/s)
# [rt] = may change while running (ros2 param set); the others are read-only after start-up.
/**:
  ros__parameters:
    model_path: ""                 # trained model file (.npz), or a shipped one by name: envelope (the default: the whole flight envelope) or paper (the paper's Table 3 box); empty: the default
    plant: "rom"                   # rom: the SVD ROM; reference: the full plant (slow; for comparisons)
    reference_plant: ""            # plant spec for plant=reference, e.g. ic3x; empty: the model's plant
    plant_modules: ['']            # modules (or packages) you trust for a plant that is not built in (a model file adds none)
    step_rate_hz: 500.0            # integration steps per second of sim time (dt = 1/step_rate_hz) (0, 20000] Hz
    publish_rate_hz: 100.0         # published states per second of sim time; must divide step_rate_hz (0, 20000] Hz [rt]
    real_time_factor: 1.0          # sim seconds per wall second; 0 = as fast as possible [0, 1000] [rt]
    publish_clock: true            # publish rosgraph_msgs/Clock on /clock
    frame_convention: "enu"        # enu: REP 103/105 ENU/FLU; ned: NED/FRD with _ned/_frd frame ids
    odom_frame_id: ""              # frame of the pose; empty: odom (enu) or odom_ned (ned)
    base_frame_id: ""              # frame of the twist and IMU; empty: base_link (enu) or base_link_frd (ned)
    fin_cmd_mode: "absolute"       # absolute: fin_cmd is the fin angles [rad]; trim_offset: deflections about the trim fins [rad] (0 holds trim)
    step_on_command: false         # lockstep driven by the controller: each accepted fin command advances exactly one step, stepped in the node's process (never in real time: ~/pause false is refused)
    fin_position_limit_deg: 20.0   # fin deflection limit |fin| [deg]; 0 = none [0, 90] [rt]
    fin_rate_limit_deg_s: 300.0    # fin rate limit [deg/s]; 0 = none [0, 1e+06] [rt]
    fin_time_constant_s: 0.0       # first-order fin lag [s]; 0 = ideal [0, 10] [rt]
    envelope_policy: "warn"        # when the state leaves the model's envelope: warn | hold | stop [rt]
    envelope_tolerance: 0.0        # fraction of each envelope width tolerated outside it [0, 10] [rt]
    envelope_ignore: ['']          # envelope variables not checked (those the model does not take are never checked)
    record: false                  # record every published and received message to a bag [rt]
    bag_directory: "bags"          # parent folder of the bags (bags/<run>/metadata.yaml + MCAP) [rt]
    bag_name: ""                   # run folder name; empty: sim_<date>_<time> [rt]
    diagnostics_rate_hz: 1.0       # diagnostics publications per wall second (0, 100] Hz [rt]
    duration_s: 0.0                # stop after this much sim time; 0 = run until shut down [0, 1e+07] s
    start_paused: false            # start paused (use ~/step or ~/pause false)
    max_catchup_s: 0.5             # sim time caught up back to back after a stall; beyond it steps are missed [0, 60] s
    spin_us: 200.0                 # busy-wait before each deadline [us] (lower lateness, more CPU) [0, 10000]
    stepper_priority: 0            # SCHED_FIFO priority 1-99 of the stepping process (needs CAP_SYS_NICE); 0 = normal [0, 99]
    stepper_slice_us: 100.0        # scheduler time slice [us] asked by the stepping process (Linux 6.12+ EEVDF, unprivileged; 0 or 100-100000); 0 = kernel default [0, 100000]
    timing_log: ""                 # write per-step timings (.npz) here at exit
    turbulence: "none"             # Dryden turbulence by MIL-F-8785C probability of exceedance: none, light (1e-2), moderate (1e-3), severe (1e-5) or extreme (1e-6)
    turbulence_seed: 1             # seed of the turbulence (the same seed, the same gusts) [0, 2.14748e+09]
    wind_ned_mps: [0.0, 0.0, 0.0]  # steady wind: the air's velocity north, east, down [-200, 200] m/s
    gusts: ['']                    # 1-cos gusts 'axis,amplitude,length_m,start_s[,hold]' (axis u v w [m/s] or p q r [rad/s])
    imu_gyro_noise_density: 0.0    # IMU gyro white noise (angle random walk) [0, 1] rad/s/sqrt(Hz)
    imu_gyro_bias: 0.0             # IMU gyro fixed bias [-1, 1] rad/s
    imu_gyro_bias_sigma: 0.0       # IMU gyro initial bias spread, drawn from sensor_seed [0, 1] rad/s
    imu_gyro_bias_walk: 0.0        # IMU gyro bias random walk [0, 1] rad/s^2/sqrt(Hz)
    imu_gyro_scale_factor: 0.0     # IMU gyro scale-factor error (fraction) [-0.5, 0.5]
    imu_accel_noise_density: 0.0   # IMU accelerometer white noise [0, 10] m/s^2/sqrt(Hz)
    imu_accel_bias: 0.0            # IMU accelerometer fixed bias [-10, 10] m/s^2
    imu_accel_bias_sigma: 0.0      # IMU accelerometer initial bias spread [0, 10] m/s^2
    imu_accel_bias_walk: 0.0       # IMU accelerometer bias random walk [0, 10] m/s^3/sqrt(Hz)
    imu_accel_scale_factor: 0.0    # IMU accelerometer scale-factor error (fraction) [-0.5, 0.5]
    sensor_seed: 1                 # seed of the IMU errors [0, 2.14748e+09]
