# @package _global_
# The seed report's Tables 2-3 (distillation) at this machine's scale, on the default scene:
#   python train.py -m experiment=distillation            # scale=paper: the seed's 10k/100k steps
# The jobs run in this order (later ones read earlier ones' run dirs): the teacher for N and 10N steps, the
# student alone for N and 10N, the student distilled from each teacher for N, and the student alone for the
# wall time each distilled run took. Each job's dir is <sweep dir>/<job>_s<seed>/ (seeds=K: K of each).
defaults:
  - /scale: cpu
  - /distill_grid: student_N
data:
  precrop_steps: 100   # the default scene is not mostly background, and N-step runs should see whole views
hydra:
  sweep:
    dir: multiruns/distillation/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.distill_grid}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      distill_grid: teacher_N,teacher_10N,student_N,student_10N,distilled_N,distilled_10N,distilled_10N_no_novel,student_time_N,student_time_10N
