# The emulated robot: `ros2 run hopper_driver driver_node --ros-args --params-file
# <share>/hopper_driver/config/emulated.yaml` (the same as `-p emulate:=true`).
driver_node:
  ros__parameters:
    emulate: true
    emulator_clock: stepped   # the driver's loop steps the board: the robot's time ignores host stalls
# With emulator_clock: threaded the board is a thread on the wall clock in the driver's process; a
# loaded 2-core host stalls it by 20-40 ms, so raise stale_timeout_s / optoforce_stale_timeout_s.
