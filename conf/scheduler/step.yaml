# lr multiplied by gamma every step_size steps.
_target_: torch.optim.lr_scheduler.StepLR
_partial_: true
step_size: 1000
gamma: 0.5
