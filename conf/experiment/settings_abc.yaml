# @package _global_
# The seed homework's settings A, B and C (conf/abc_setting/), on the default scene.
#   python train.py -m experiment=settings_abc [seeds=3] [experiment_scale=paper]   -> <sweep dir>/<setting>_s<seed>/
# An epoch is a pass over every training ray; at experiment_scale=cpu an "epoch" is grid.epoch_fraction (1/16) of one
# (trainer.limit_train_batches), so A's 16 epochs make one pass and B's and C's 8 half a pass. The seed's
# step schedule halved the lr after every epoch, i.e. once per pass over the training rays; at experiment_scale=cpu the
# lr is multiplied by grid.epoch_gamma (0.5 ** (1/16)) after each sixteenth of a pass, so it still halves once
# per pass (x0.5 per sixteenth would leave 1/65536 of the lr after A's 400 steps: the 8x256 field stopped
# learning near 9 dB train PSNR and fell to 6 once whole views came). Samples: the paper's 64 coarse, 64 importance.
defaults:
  - /experiment_scale: cpu
  - /abc_setting: A
system:
  scheduler_interval: epoch
scheduler:
  step_size: 1
  gamma: ${grid.epoch_gamma}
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
