# driver_node parameters (ROS 2 parameter-file format): the declared defaults, written out (a test
# holds them equal). `--ros-args --params-file <this>` passes a copy, `-p name:=value` single entries.
driver_node:
  ros__parameters:
    config_file: ""             # a parameter file whose driver_node block applies under the command line
    robot_id: hopper            # in every state; its services /<robot_id>/driver/estop, ...
    # --- bus -------------------------------------------------------------------------------
    interface: socketcan        # python-can interface; the robot: socketcan on can0
    channel: can0
    bitrate: 1000000
    emulate: false              # true: the emulated robot in this process on a virtual bus
    emulator_robot: real
    emulator_seed: 0
    emulator_joint_damping: [-1.0, -1.0]   # [N m s/rad] the emulated robot's true hip, knee damping; < 0: the set's
    emulator_torque_scale: 1.0  # the emulated motors' true torque constant / kt (the learning side never sees either)
    emulator_latency_ms: 4      # stepped clock: age of each published state [ms] (sensing-to-torque latency less the bus's 1 ms)
    emulator_test_stand: 0.0    # > 0: base clamped on the rail at this height [m], joints free (identification)
    emulator_initial_state: [0.2, 0.0, 1.3, 0.0, 2.3, 0.0]   # x0^1 of the paper
    emulator_floor_height: 0.0  # [m] where the rail meets the emulated floor (moving: its fixed side's height)
    emulator_slope: 0.0         # [rad], positive rises towards the knee side (+x)
    emulator_moving_floor_hz: 0.0   # > 0: the paper's moving slope at this drive frequency; 0: fixed floor
    emulator_moving_floor_slopes: [-0.08726646259971647, 0.2617993877991494]   # [rad] -5..15 deg (paper)
    emulator_moving_floor_pivot_x: -0.3   # [m] x of the moving floor's fixed side
    emulator_moving_floor_phase: 0.0      # [rad] of the drive at t = 0
    emulator_clock: stepped     # stepped: the driver's loop steps the board | threaded: the board on its own thread
    calibration_file: ""        # YAML written by `ros2 run hopper_driver calibrate`
    stamp_source: ros_time      # ros_time | steps (0, 10 ms, 20 ms, ... as sim_node stamps)
    diagnostics_period_s: 1.0
    wait_for_subscribers: 0     # hold the first state until this many subscribers (policy, recorder)
    emulator_operator: true     # emulated robot: while the posture is held, the base is held at emulator_initial_state's height
    hold_angles: [1.3, 2.3]     # [rad] hip, knee held by /hopper/driver/hold_posture (x0^1's)
    # --- motors (torque = kt * gear * Iq; 0.025 * 3 * 9 A = 0.675 N m, the paper's real limit) --
    kt: 0.025
    gear: 3.0
    current_limit: 9.0
    torque_limit: 0.675
    # --- sensors ---------------------------------------------------------------------------
    robot: real                 # hopper_common parameter set (leg lengths for the height filter)
    height_adc_channel: a       # ADC input of the rail height sensor
    contact_force_threshold: 0.5
    optoforce_rate_hz: 333.0    # 1000, 333, 100, 30, 10 (1000 with the board's 1 kHz streams: ~87 % bus load)
    optoforce_filter_hz: 150.0  # 0 (none), 500, 150, 50, 15, 5, 1.5
    zero_optoforce_on_start: true   # the foot must be in the air at start-up
    height_noise_m: 0.0006
    flight_accel_noise: 2.0
    stance_accel_noise: 40.0
    kinematic_rate_noise: 0.03
    joint_rate_window_s: 0.004  # the board differences the encoder over this span for its velocity frames
    # --- posture hold between runs (/hopper/driver/hold_posture) ---------------------------
    hold_kp: 1.0                # N m/rad
    hold_kd: 0.02               # N m s/rad
    hold_torque_limit: 0.3      # N m (at most torque_limit)
    # --- board -----------------------------------------------------------------------------
    control_period_s: 0.01
    can_receive_timeout_ms: 100
    startup_timeout_s: 0.5
    # --- safety: any of these latches safe mode (zero torque) until re-armed ----------------
    hip_limits: [-0.8, 2.6]     # rad (checked once calibrated)
    knee_limits: [-0.4, 3.1]
    joint_limit_action: trip    # at a joint limit: trip (latch safe mode) | clamp (zero the outward torque, latch only hard_limit_margin beyond)
    hard_limit_margin: 0.1      # rad beyond the limits where clamp still latches (short of the mechanical stops)
    joint_velocity_limit: 350.0 # rad/s
    safe_damping: 0.0           # N m s/rad, only after a limit violation (sensors fine)
    watchdog_periods: 3         # no fresh command this long: zero current (not latched)
    stale_timeout_s: 0.005      # board streams at 1 kHz
    optoforce_stale_timeout_s: 0.008
    max_bad_optoforce_packets: 3
    optoforce_stuck_packets: 4
    encoder_stuck_time_s: 0.008
    encoder_stuck_min_rate: 3.0
    adc_stuck_travel_m: 0.003   # m the motion model moves the base while the ADC value stays frozen
    check_adc_stuck: true
    error_frame_limit: 3
    error_frame_window_s: 0.1
