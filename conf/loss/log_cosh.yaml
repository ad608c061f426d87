# log(cosh(residual)), overflow-free.
_target_: nerf_lab.engine.losses.LogCoshLoss
