# @package _global_
# The NeRF paper's Blender setting: 8x256 model, 64+128 samples, 4096-ray batches, lr 5e-4 decayed to 0.1x
# over the run (the paper trains 100-300k steps on a GPU). python train.py experiment=paper data=blender data.root=...
defaults:
  - override /model: default

data:
  batch_size: 4096
trainer:
  max_steps: 200000
  val_check_interval: 5000
callbacks:
  model_checkpoint:
    every_n_train_steps: 5000
