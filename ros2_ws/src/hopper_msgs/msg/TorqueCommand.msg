# Joint torques for one control step.
# header.stamp is the stamp of the HopperState this command answers: it measures latency and tells
# a lockstep simulator that the command is for its current step.

std_msgs/Header header

float64 hip   # [N m]
float64 knee  # [N m]
