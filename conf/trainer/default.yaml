_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
max_steps: 3500
max_time: null           # a wall-clock budget for fit, e.g. 00:00:10:00 (DD:HH:MM:SS); stops at whichever comes first
accelerator: auto
devices: 1
precision: auto           # bf16-mixed on the CPU and bf16 GPUs, 16-mixed (loss scaler) on older GPUs; or 32-true
check_val_every_n_epoch: null
val_check_interval: 1000
num_sanity_val_steps: 0
log_every_n_steps: 25
enable_model_summary: false
deterministic: false
