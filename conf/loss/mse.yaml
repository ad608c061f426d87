_target_: nerf_lab.engine.losses.MSELoss
