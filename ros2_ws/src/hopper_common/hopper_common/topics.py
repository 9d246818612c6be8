"""Topic and service names of the stack, in one place (the README lists the same table)."""

from typing import Final

JOINT_STATES: Final = "/joint_states"  # sensor_msgs/JointState, joints rail, hip, knee
STATE: Final = "/hopper/state"  # hopper_msgs/HopperState at 100 Hz
COMMAND: Final = "/hopper/command"  # hopper_msgs/TorqueCommand, stamp = answered state's stamp
POLICY_OUTPUT: Final = "/hopper/policy_output"  # hopper_msgs/PolicyOutput (k, K, x_hat, u)
TERRAIN: Final = "/hopper/terrain"  # hopper_msgs/Terrain, latched (transient local)
CLOCK: Final = "/clock"  # rosgraph_msgs/Clock
DIAGNOSTICS: Final = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
ESTOP: Final = "/hopper/estop"  # std_msgs/Bool, True latches the e-stop
# hopper_msgs/HopperState: the emulated robot's true physical state, stamped as the /hopper/state it
# was measured for (driver_node with emulate:=true only; a real robot has no such thing).
EMULATOR_TRUE_STATE: Final = "/hopper/emulator/true_state"
TF: Final = "/tf"  # tf2_msgs/TFMessage: rail, hip and knee joint frames, one message per state
TF_STATIC: Final = "/tf_static"  # tf2_msgs/TFMessage, latched: world -> rail_anchor
ROBOT_DESCRIPTION: Final = "/robot_description"  # std_msgs/String, the URDF, latched (transient local)
# hopper_msgs/RobotClaim: which node controls or is which robot (transient local, 1 s liveliness lease)
CLAIMS: Final = "/hopper/claims"

# The services below are robot "hopper"'s; robot R serves them under /R instead of /hopper
# (hopper_common.robot_claim.robot_service). The e-stop topic is every robot's.
RESET_SERVICE: Final = "/hopper/reset"  # hopper_msgs/srv/ResetState
SET_TERRAIN_SERVICE: Final = "/hopper/set_terrain"  # hopper_msgs/srv/SetTerrain
ARM_SERVICE: Final = "/hopper/arm"  # std_srvs/Trigger: idle -> armed
START_SERVICE: Final = "/hopper/start"  # std_srvs/Trigger: armed -> running
DISARM_SERVICE: Final = "/hopper/disarm"  # std_srvs/Trigger: any -> idle (zero torque)
ESTOP_SERVICE: Final = "/hopper/estop/trigger"  # std_srvs/Trigger: latch the e-stop
ESTOP_RESET_SERVICE: Final = "/hopper/estop/reset"  # std_srvs/Trigger: release the e-stop latch
DRIVER_ESTOP_SERVICE: Final = "/hopper/driver/estop"  # std_srvs/Trigger: latch the driver's safe mode
DRIVER_REARM_SERVICE: Final = "/hopper/driver/rearm"  # std_srvs/Trigger: leave safe mode (re-runs start-up)
# std_srvs/SetBool: true holds the joints at driver_node's hold_angles (commands wait), false releases
DRIVER_HOLD_SERVICE: Final = "/hopper/driver/hold_posture"
