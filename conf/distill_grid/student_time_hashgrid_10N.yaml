# @package _global_
# The student alone for the wall time that distilled_hashgrid_10N took, teacher pass included (its cost.train_wall_s).
defaults:
  - override /model: small
trainer:
  max_steps: ${grid.N10}
  max_time: ${nerf_lab.train_wall_time:${hydra:runtime.output_dir}/../distilled_hashgrid_10N_s${seed}}
scheduler:
  time_budget: ${trainer.max_time}   # the lr decays over the matched time, as the distilled run's over its N steps
