# recorder_node (ros2 run hopper_controller recorder_node --ros-args --params-file <this> -p output:=DIR)
recorder_node:
  ros__parameters:
    output: ""                 # bag directory to create; "" = rosbag2_<date-time> in the working directory
    # The stack's topics (hopper_common.topics); an empty list means the same.
    topics: [/hopper/state, /hopper/emulator/true_state, /hopper/command, /hopper/policy_output, /joint_states,
             /hopper/terrain, /clock, /diagnostics, /hopper/estop, /robot_description]
    all_topics: false          # true: record every topic that appears on the graph (ros2 bag record -a)
    chunk_duration_s: 1.0      # data per MCAP chunk: the most a SIGKILL can lose
    discovery_period_s: 0.5    # how often new topics / publisher QoS are looked at
