# The iLQR optimisation on the `real` parameter set (0.435 kg, 0.675 N m): merged key by key over
# optimize.yaml. `pipeline --robot real`, `learn_on_robot` and `next_policy` read it. The measured
# robot is 1.7x heavier with half the torque; two of the sim robot's settings do not carry over
# (seed 0, x0^1, 50 iterations, `optimize --config` on each; this stack's measurements):
simulator:
  robot: real
horizon:
  # Landing from x0^1 its hip sinks to 0.04-0.05 m however the first 20 steps are optimised, so at
  # the sim robot's 0.06 m the horizon never grows past 20 steps (PHVS 0.001 after 50 iterations).
  min_base_height: 0.035
cost:
  # The paper's landing posture (1.3, 2.3) is a deep crouch this robot cannot push out of: PHVS
  # 0.032 (x0^1) / 0.029 (x0^2). A straighter leg at touch-down: (1.0, 1.8) 0.063 (a knee fall),
  # (0.8, 1.4) 0.083 / 0.062, (0.6, 1.0) 0.051.
  land_target: [0.8, 1.4]
