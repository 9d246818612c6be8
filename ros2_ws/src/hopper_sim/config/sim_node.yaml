# Parameters of hopper_sim/sim_node (ros2 run hopper_sim sim_node --ros-args --params-file <this>).
hopper_sim:
  ros__parameters:
    robot_id: hopper           # in every state; its services /<robot_id>/reset, /<robot_id>/set_terrain
    robot: sim                 # parameter set of hopper_common.robot: sim | real
    substep_s: 0.0005          # physics substep; 20 per 10 ms control step
    contact_threshold: -1.0    # foot force cutoff for c [N]; < 0: the robot's contact_force_threshold
    friction: 0.5              # foot friction coefficient
    solver_iterations: 50
    action_noise: 0.0          # beta of u + N(0, beta I) [N^2 m^2]
    seed: 0
    initial_state: [0.2, 0.0, 1.3, 0.0, 2.3, 0.0]   # x0^1 without c
    floor_height: 0.0
    slope: 0.0                 # [rad], positive rises towards the knee side (+x)
    moving_floor_hz: 0.0       # > 0: the paper's moving slope at this drive frequency (hopper_sim.moving_floor); 0: fixed
    moving_floor_slopes: [-0.08726646259971647, 0.2617993877991494]   # [rad] the slope sweeps -5..15 deg (paper)
    moving_floor_pivot_x: -0.3 # [m] x of the moving floor's fixed side, at height floor_height
    moving_floor_phase: 0.0    # [rad] of the drive at t = 0
    clock_mode: realtime       # realtime | lockstep
    lockstep_timeout_s: 1.0    # lockstep: zero torque after waiting this long for the command
    warning_period_s: 1.0      # throttle of the bad-command warnings
    realtime_priority: 0       # > 0: SCHED_FIFO priority of the sim and executor threads (root)
    wait_for_subscribers: 0    # hold t = 0 until this many /hopper/state subscribers and a commander are matched
    peer_settle_s: 0.2         # after matching: time for the readers to match back (DDS matches each end separately)
    diagnostics_period_s: 1.0  # the command and real-time counters go to /diagnostics this often
