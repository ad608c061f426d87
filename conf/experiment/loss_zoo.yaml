# @package _global_
# The seed report's Table 1: the CPU preset trained with each loss of the zoo, on the default scene.
#   python train.py -m experiment=loss_zoo [seeds=3] [experiment_scale=paper] [data=blender data.root=...]
#   -> <sweep dir>/<loss>[_s<seed>]/
defaults:
  - /experiment_scale: cpu
trainer:
  max_steps: ${grid.steps}
hydra:
  sweep:
    dir: multiruns/loss_zoo/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.loss}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      loss: mse,huber,log_cosh,ssim
