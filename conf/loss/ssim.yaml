# 1 - SSIM over pixel patches, optionally mixed with MSE. SSIM needs image structure, so with this loss the
# data module's batch_mode=auto draws patch batches (data.n_patches patches of data.patch_size^2 rays a step;
# auto: 16 of 8x8, sized to the 7x7 window: nerf_lab/engine/losses.py SSIMLoss says why).
_target_: nerf_lab.engine.losses.SSIMLoss
window: 7
sigma: 1.5
mse_weight: 0.0
