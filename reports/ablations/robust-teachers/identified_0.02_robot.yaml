# Written by hopper_learning identify (test-stand excitation, least squares).
# 399 intervals (3.99 s of test-stand data), torque lag 0.45 of a period, residual rms 4.43e-05 N m s
# hip damping [N m s/rad] = 0.019646 +- 4.3e-05 (0.2 %)
# knee damping [N m s/rad] = 0.020024 +- 3.4e-05 (0.2 %)
# torque scale = 1.0059 +- 0.0016 (0.2 %)
# +- is the block-bootstrap spread over the data (noise); model error is not in it
# The torque scale is reported, not applied: the simulator's torques are the commanded ones.
robot:
  base: real
  joint_damping:
  - 0.01964641000644998
  - 0.02002354564858717
  damping_source: 'unknown: identified (hip 0.019646 +- 4.3e-05, knee 0.020024 +-
    3.4e-05) from identify --bags runs/ident/d0.02/bag'
