# @package _global_
# The seed report's Tables 2-3 (distillation) at this machine's scale, on the default scene:
#   python train.py -m experiment=distillation            # experiment_scale=paper: the seed's 10k/100k steps
# The jobs run in this order (later ones read earlier ones' run dirs): the 8x256 teacher for N and 10N steps and
# the hash-grid teacher for 10N, the student alone for N and 10N, the student distilled from each teacher for N,
# and the student alone for the wall time each distilled run took. Each job's dir is <sweep dir>/<job>_s<seed>/ (seeds=K: K of each).
defaults:
  - /experiment_scale: cpu
  - /distill_grid: student_N
hydra:
  sweep:
    dir: multiruns/distillation/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.distill_grid}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      distill_grid: teacher_N,teacher_10N,teacher_hashgrid_10N,student_N,student_10N,distilled_N,distilled_10N,distilled_10N_no_novel,distilled_hashgrid_10N,student_time_N,student_time_10N,student_time_hashgrid_10N
