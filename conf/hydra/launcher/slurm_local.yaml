# The SLURM launcher's dry run on this machine: the same submitit jobs as local subprocesses
# (hydra-submitit-launcher: pip install -e '.[slurm]'):  python train.py -m hydra/launcher=slurm_local ...
# All jobs of a sweep start at once, so jobs x cpus_per_task should not exceed the cores. A job's
# stdout/stderr and pickles: <sweep dir>/.submitit/<job id>/. Extends the plugin's submitit_local config
# (which hydra/launcher=submitit_local selects bare: no CPU count, so each job's torch takes every core).
defaults:
  - submitit_local
  - _self_
timeout_min: 60        # a job is killed after this many minutes
cpus_per_task: 1       # torch threads of each job (threads=auto); null: torch's default, every core
gpus_per_node: null    # GPUs per job (submitit sets CUDA_VISIBLE_DEVICES for each)
