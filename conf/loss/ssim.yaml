# @package _global_
# 1 - SSIM over pixel patches, optionally mixed with MSE. SSIM needs image structure, so this loss also
# switches the data module to patch batches (n_patches patches of patch_size^2 rays per step).
loss:
  _target_: nerf_lab.losses.SSIMLoss
  window: 11
  sigma: 1.5
  mse_weight: 0.0
data:
  batch_mode: patches
  patch_size: 16
  n_patches: 4
