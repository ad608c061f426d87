_target_: nerf_lab.losses.MSELoss
