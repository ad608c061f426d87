# Huber: quadratic below delta, linear above.
_target_: nerf_lab.engine.losses.HuberLoss
delta: 0.1
