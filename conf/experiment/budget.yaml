# @package _global_
# Settings compared at equal wall-clock time, not equal steps, at several budgets (grid.budgets: 1, 2, 5 and 10
# minutes at experiment_scale=cpu), so that the report's PSNR-against-time plot has a curve per setting and its Pareto
# frontier. Each run trains for grid.budget with its lr decay following the clock (scheduler.time_budget), so
# a run the clock stops has decayed to its final lr all the same; its start-up is a fifth of the budget at
# most (data.precrop_steps=auto).   python train.py -m experiment=budget [seeds=3] [experiment_scale=paper]
#   [grid.budgets=00:00:05:00] [budget_setting=fast,hashgrid]
defaults:
  - /experiment_scale: cpu
  - /budget_setting: fast
trainer:
  max_steps: 1000000
  max_time: ${grid.budget}
scheduler:
  time_budget: ${trainer.max_time}
hydra:
  sweep:
    dir: multiruns/budget/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.budget_setting}_${nerf_lab.seconds_label:${grid.budget}}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      budget_setting: fast,small,paper_cpu,fast_occupancy,hashgrid
      grid.budget: ${grid.budgets}
