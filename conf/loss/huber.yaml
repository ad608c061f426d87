# Huber: quadratic below delta, linear above.
_target_: nerf_lab.losses.HuberLoss
delta: 0.1
