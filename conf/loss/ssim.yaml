# @package _global_
# 1 - SSIM over pixel patches, optionally mixed with MSE. SSIM needs image structure, so this loss also
# switches the data module to patch batches (n_patches patches of patch_size^2 rays per step).
# Sixteen 8x8 patches (a 7x7 window) rather than four 16x16 (an 11x11 window), the same 1024 rays: with four
# patches many batches of a mostly empty scene hold only background, whose SSIM a white render maximises, and
# the field empties after the start-up (docs/startup.md: SSIM's collapse; tests/test_collapse.py).
loss:
  _target_: nerf_lab.engine.losses.SSIMLoss
  window: 7
  sigma: 1.5
  mse_weight: 0.0
data:
  batch_mode: patches
  patch_size: 8
  n_patches: 16
