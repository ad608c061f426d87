# A Blender-format scene dir (transforms_{train,val,test}.json + RGBA PNGs), e.g. the NeRF synthetic lego:
#   python train.py data=blender data.root=/path/to/lego data.resolution=100
_target_: nerf_lab.data.datamodule.NeRFDataModule
root: ???
scene: null
cache_dir: ${paths.cache_dir}/scenes
resolution: 100           # working width in pixels; the focal length is scaled to match
background: [1.0, 1.0, 1.0]
near: 2.0                 # the NeRF paper's bounds for the Blender scenes
far: 6.0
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
val_views: 4
test_views: 25
