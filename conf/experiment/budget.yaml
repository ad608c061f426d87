# @package _global_
# Settings compared at equal wall-clock time, not equal steps: each trains for grid.budget (5 minutes at
# scale=cpu) with its lr decay following the clock (scheduler.time_budget), so a run the clock stops has
# decayed to its final lr all the same.   python train.py -m experiment=budget [seeds=3] [scale=paper]
defaults:
  - /scale: cpu
  - /budget_setting: fast
trainer:
  max_steps: 1000000
  max_time: ${grid.budget}
scheduler:
  time_budget: ${trainer.max_time}
hydra:
  sweep:
    dir: multiruns/budget/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.budget_setting}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      budget_setting: fast,small,paper_cpu
