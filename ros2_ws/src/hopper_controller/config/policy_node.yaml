# policy_node with the simulator (the defaults, written out). Use:
#   ros2 run hopper_controller policy_node --ros-args --params-file <share>/config/policy_node.yaml
policy_node:
  ros__parameters:
    policy_kind: feedback_net      # feedback_net | torque_net | tvlg | pd_hop
    policy_file: ""                # "" = share/hopper_controller/policies/default_feedback.policy.safetensors
                                   # (pd_hop: built-in); a file or a run folder with one file of the kind
    robot_id: hopper               # the robot controlled: its states only, its services /<robot_id>/arm, ...
    robot: sim                     # parameter set for the torque clamp: sim (1.3 N m) | real (0.675 N m)
    torque_limit: 0.0              # clamp [N m]; 0 = the robot's max_torque, never above it
    beta: 0.0                      # action noise variance, Sigma = beta I [N^2 m^2]
    seed: 0                        # action-noise generator seed
    autostart: true                # run on the first valid state
    auto_recover: true             # a fault (invalid/stale state) clears on the next valid state
    watchdog_periods: 3.0          # no state for this many control periods while running = fault
    control_period_s: 0.01
    watchdog_backstop_s: 1.0       # no state for this much wall time = fault, even if the robot's clock stopped
    diagnostics_period_s: 1.0
    state_queue_depth: 10          # states waiting to be answered; 1 = only the newest after a stall
    executor: events               # events (C++ EventsExecutor, cheap) | single_threaded
    realtime_priority: 0           # > 0: SCHED_FIFO priority of all node threads (root or CAP_SYS_NICE)
