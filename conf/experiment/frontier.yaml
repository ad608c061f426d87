# @package _global_
# The accuracy-per-second frontier: the vanilla MLP, the same with empty-space skipping, and the hash grid,
# each at the same wall-clock budgets (grid.frontier_budgets: 2 and 5 minutes at experiment_scale=cpu), the lr decay
# following the clock as in experiment=budget. The report's PSNR-against-time plot draws the frontier.
#   python train.py -m experiment=frontier [seeds=3] [experiment_scale=paper] [data=blender data.root=...]
# frontier_setting=mlp,mlp_occupancy,hashgrid,voxels adds the voxel grid (model=voxels)
defaults:
  - /experiment_scale: cpu
  - /frontier_setting: mlp
trainer:
  max_steps: 1000000
  max_time: ${grid.budget}
scheduler:
  time_budget: ${trainer.max_time}
hydra:
  sweep:
    dir: multiruns/frontier/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.frontier_setting}_${nerf_lab.seconds_label:${grid.budget}}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      frontier_setting: mlp,mlp_occupancy,hashgrid
      grid.budget: ${grid.frontier_budgets}
