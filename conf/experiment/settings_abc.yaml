# @package _global_
# The seed homework's settings A, B and C (conf/abc_setting/), on the default scene.
#   python train.py -m experiment=settings_abc [seeds=3] [scale=paper]   -> <sweep dir>/<setting>_s<seed>/
# An epoch is a pass over every training ray; at scale=cpu an "epoch" is grid.epoch_fraction (1/16) of one
# (trainer.limit_train_batches), so A's 16 epochs make one pass and B's and C's 8 half a pass. The step
# schedule halves the lr after every such epoch. Samples: the paper's 64 coarse, 64 importance.
defaults:
  - /scale: cpu
  - /abc_setting: A
system:
  scheduler_interval: epoch
scheduler:
  step_size: 1
  gamma: 0.5
trainer:
  max_steps: -1
  max_epochs: ${epochs}
  limit_train_batches: ${grid.epoch_fraction}
data:
  precrop_steps: 100
hydra:
  sweep:
    dir: multiruns/settings_abc/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.abc_setting}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      abc_setting: A,B,C
