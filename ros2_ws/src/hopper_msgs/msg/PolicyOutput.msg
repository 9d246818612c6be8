# The interpretable terms of a feedback policy for one state: u = k + K (x - x_hat).
# header.stamp is the stamp of the HopperState the output answers.

std_msgs/Header header

float64[2] k           # feedforward torque (hip, knee) [N m]
float64[14] gains      # K, 2 x 7, row-major (row 0: hip torque, row 1: knee torque)
float64[7] x_desired   # x_hat, the desired state, in the HopperState order
float64[2] u           # the action mean (before noise and clamping) [N m]
string policy          # which policy produced it (kind and file)
