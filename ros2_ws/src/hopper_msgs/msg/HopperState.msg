# The paper's 7-D state x = (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c), in that order,
# plus the measured foot normal force. Published at 100 Hz by sim_node and driver_node alike.
# Angles: hip from the downward vertical, knee as flexion.

std_msgs/Header header

float64 h           # base (hip) height along the rail, world frame [m]
float64 h_dot       # [m/s]
float64 phi_h       # hip angle from the downward vertical [rad]
float64 phi_h_dot   # [rad/s]
float64 phi_k       # knee flexion [rad]
float64 phi_k_dot   # [rad/s]
bool contact        # c: the foot normal force exceeds the contact cutoff
float64 foot_force  # foot normal force [N]

# Which robot measured this state: the robot_id parameter of the sim_node or driver_node that
# published it. policy_node answers only the states of its own robot_id.
string robot_id
