# lr decays exponentially to final_ratio x its start over the run (NeRF: 0.1).
_target_: nerf_lab.training.schedules.exponential_decay
_partial_: true
final_ratio: 0.1
total_steps: ${trainer.max_steps}
# mip-NeRF's lr delay: the lr rises from warmup_start_ratio x to 1x over warmup_steps (quarter sine)
warmup_steps: 0
warmup_start_ratio: 0.01
# ${trainer.max_time}: the decay follows the wall-clock budget too (whichever is further along, steps or
# time), so a run the clock stops still ends decayed; null: steps only
time_budget: null
