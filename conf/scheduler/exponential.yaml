# lr decays exponentially to final_ratio x its start over the run (NeRF: 0.1).
_target_: nerf_lab.system.exponential_decay
_partial_: true
final_ratio: 0.1
total_steps: ${trainer.max_steps}
