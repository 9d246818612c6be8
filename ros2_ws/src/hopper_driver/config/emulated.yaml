# Overrides for the emulated robot: `ros2 run hopper_driver driver_node --ros-args --params-file
# <share>/hopper_driver/config/emulated.yaml` (or just -p emulate:=true for the strict defaults).
# The emulated board is a Python thread in the driver's own process: under load the interpreter
# delays it by up to ~20 ms, which the 5 ms stream timeouts of the real bus would call a stall.
driver_node:
  ros__parameters:
    emulate: true
    stale_timeout_s: 0.04
    optoforce_stale_timeout_s: 0.04
