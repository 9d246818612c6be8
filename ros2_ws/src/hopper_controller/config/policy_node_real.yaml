# policy_node on the real robot: torque limits of the measured robot, nothing moves until an
# operator arms and starts (ros2 service call /hopper/arm std_srvs/srv/Trigger, then /hopper/start),
# and a fault (invalid or stale state) latches until the operator re-arms.
policy_node:
  ros__parameters:
    policy_kind: feedback_net
    policy_file: ""               # "": the bundled net trained on the real set (default_feedback_real)
    robot_id: hopper               # the robot controlled: its states only, its services /<robot_id>/arm, ...
    robot: real                    # clamp to 0.675 N m
    torque_limit: 0.0
    beta: 0.0
    seed: 0
    autostart: false
    auto_recover: false
    watchdog_periods: 3.0
    control_period_s: 0.01
    watchdog_backstop_s: 1.0       # no state for this much wall time = fault, even if the robot's clock stopped
    diagnostics_period_s: 1.0
    state_queue_depth: 10          # states waiting to be answered; 1 = only the newest after a stall
    executor: events               # events (C++ EventsExecutor, cheap) | single_threaded
    realtime_priority: 0           # > 0: SCHED_FIFO priority of all node threads (root or CAP_SYS_NICE)
