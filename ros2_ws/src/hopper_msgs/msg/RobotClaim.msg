# One node's claim to a robot, on /hopper/claims (transient local, automatic liveliness, 1 s lease).
# At most one live claimant per robot_id and role: a newer claimant that sees an older live claim
# for the same robot and role refuses to run (hopper_common.robot_claim).

string robot_id     # the robot this node acts on or for
string role         # "controller" (policy_node) or "robot" (sim_node, driver_node)
string node         # the claimant's node name
int32 pid           # the claimant's process id on its host
string host         # the claimant's host name
int64 start_ns      # when the claim was made, wall clock since the epoch [ns]; the older claim wins
string uuid         # unique per claim: breaks a tie of start_ns, tells a node its own claim
