# The `real` set with its unknown joint damping replaced by a nominal value chosen from the prior alone:
# the log-midpoint of the plausible range PLAUSIBLE_JOINT_DAMPING = 0.005-0.03 N m s/rad,
# sqrt(0.005 * 0.03) = 0.01225, rounded to 0.012. Not identified, not tuned per damping.
robot:
  base: real
  joint_damping: [0.012, 0.012]
  damping_source: "unknown: nominal at the plausible range's log-midpoint, sqrt(0.005 * 0.03) = 0.012 (a choice from the prior, not identified)"
