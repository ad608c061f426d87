# @package _global_
# The seed report's Tables 2-3 without distillation: the 2x128 student (model=small) against the paper's 8x256
# field, each for N and 10N steps (the distillation grid's jobs; at scale=cpu N = 500 and the 8x256 field takes
# 32+32 samples and 256-ray batches).   python train.py -m experiment=architecture [seeds=3] [scale=paper]
defaults:
  - /scale: cpu
  - /distill_grid: student_N
data:
  precrop_steps: 100   # as in experiment=distillation: N-step runs should see whole views
hydra:
  sweep:
    dir: multiruns/architecture/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.distill_grid}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      distill_grid: student_N,student_10N,teacher_N,teacher_10N
