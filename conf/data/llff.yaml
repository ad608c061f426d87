# An LLFF capture (LLFF's imgs2poses / the NeRF paper's real scenes): poses_bounds.npy + images_<factor>/,
#   python train.py data=llff data.root=/path/to/fern
# Poses in OpenGL's axes, recentred on their average and scaled so that the nearest bound is 1/bd_factor;
# every llffhold-th view held out for testing (and validation); forward-facing scenes train in NDC.
_target_: nerf_lab.data.datamodule.NeRFDataModule
root: ???
scene: null
reader:
  _target_: nerf_lab.data.llff.read_llff
  _partial_: true
  factor: null            # images_<factor>/; null: images/ if present, else the one images_<k>/ there is
  llffhold: 8             # every 8th view held out (LLFF's and the NeRF paper's split)
  bd_factor: 0.75
cache_dir: ${paths.cache_dir}/scenes
resolution: null          # working width in pixels; null keeps the files' size (fern: 504x378 in images_8)
background: auto          # auto: black (a photo has no known background)
near: auto                # auto: from the capture (NDC: 0 and 1)
far: auto
ndc: auto                 # auto: NDC for a forward-facing capture; true / false force it
scene_type: auto          # auto: from the cameras (forward | 360)
contraction: auto         # auto: on for a 360° scene (mip-NeRF 360's contraction, lin-disparity samples)
batch_size: 1024
# auto: what the loss asks for (rays; loss=ssim: sixteen 8x8 patches a step, nerf_lab/engine/losses.py)
batch_mode: auto          # rays | patches
patch_size: auto
n_patches: auto
# The start-up (docs/startup.md: Start-up): its ray batches (and patches) come from the central precrop_frac of each
# view, and its loss is system.model.startup_loss. auto: a fifth of trainer.max_steps, at most 500 steps
precrop_steps: auto
precrop_frac: 0.5
precrop_seconds: auto
val_views: null
test_views: null
