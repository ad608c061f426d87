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
batch_mode: rays
patch_size: 32
n_patches: 1
# NeRF's precrop: the first precrop_steps ray batches come from the central precrop_frac of each view
precrop_steps: 500
precrop_frac: 0.5
val_views: null
test_views: null
