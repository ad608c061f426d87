# A scene of the built-in simulator (conf/scene/<name>.yaml), generated once into the cache dir.
_target_: nerf_lab.data.datamodule.NeRFDataModule
scene: default
root: null
cache_dir: ${paths.cache_dir}/scenes
resolution: null          # keep the simulator's resolution
background: auto        # auto: from the scene spec
near: auto              # auto: from the bounding sphere and camera orbit
far: auto
batch_size: 1024
# auto: what the loss asks for (rays; loss=ssim: sixteen 8x8 patches a step, nerf_lab/engine/losses.py)
batch_mode: auto          # rays | patches
patch_size: auto
n_patches: auto
# The start-up (docs/startup.md: Start-up): its ray batches (and patches) come from the central precrop_frac of each
# view, NeRF's precrop, and its loss is system.model.startup_loss. auto: a fifth of trainer.max_steps, at most 500
# steps, and with trainer.max_time at most a fifth of that budget (nerf_lab.training.run.startup_length)
precrop_steps: auto
precrop_frac: 0.5
precrop_seconds: auto
val_views: null
test_views: null
