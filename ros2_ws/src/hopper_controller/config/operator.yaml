# operator console (ros2 run hopper_controller operator --ros-args --params-file <this>)
hopper_operator:
  ros__parameters:
    realtime_priority: 0   # > 0: SCHED_FIFO priority of the console's threads (needs the right)
