# @package _global_
# The seed report's Tables 2-3 without distillation: the 2x128 student (model=small) against the paper's 8x256
# field, each for N and 10N steps (the distillation grid's jobs).   python train.py -m experiment=architecture
# [seeds=3] [experiment_scale=paper]. One factor per comparison: both fields train with the same batch, samples per ray,
# learning rate and schedule and start-up (grid.arch_*: at experiment_scale=cpu N = 500, 256-ray batches, 32+32 samples,
# the paper's lr 5e-4); the jobs' configs differ only in the field and the step count (tests/test_experiments.py).
defaults:
  - /experiment_scale: cpu
  - /distill_grid: student_N
model:
  n_coarse: ${grid.arch_n_coarse}
  n_fine: ${grid.arch_n_fine}
  micro_batch: ${grid.arch_micro_batch}
  lr: ${grid.arch_lr}
data:
  batch_size: ${grid.arch_batch}
hydra:
  sweep:
    dir: multiruns/architecture/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.distill_grid}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      distill_grid: student_N,student_10N,teacher_N,teacher_10N
