# The recipe of one training run. Groups are swapped from the command line (`model=small loss=huber`);
# the order of the defaults list decides who overrides whom: experiment and debug patch everything above.
defaults:
  - _self_
  - data: synthetic
  - preprocess: none
  - optimizer: adam
  - model: fast
  - system: default
  - loss: mse
  - scheduler: exponential
  - trainer: default
  - callbacks: default
  - distill: none
  - logger: csv
  - paths: default
  - hydra: default
  - experiment: null
  - hparams_search: null   # hparams_search=optuna: a search by Optuna (docs/scale-out.md: Scale-out)
  - debug: null

task_name: train
seed: 0
# seeds=K in a sweep of an experiment: every setting with seeds 0 ... K-1 (the report gives mean ± std)
seeds: 1
# torch threads of each run: auto gives each job of a parallel sweep its share of the cores (usable cores //
# hydra.launcher.n_jobs under joblib, cpus_per_task under submitit; nerf_lab/training/launchers.py) and leaves a
# single run torch's default (all cores); a whole number sets every run's; null never touches them
threads: auto
# A previous run's checkpoint (e.g. runs/<stamp>/checkpoints/last.ckpt): the run resumes at its step with
# that run's config; only value overrides (trainer.max_steps=...) given here are applied on top.
ckpt_path: null
# glibc malloc keeps freed activation blocks for reuse (+6-28% train rays/s here, docs/performance.md: Performance);
# allocator=null leaves malloc as it is.
allocator:
  _target_: nerf_lab.training.allocator.keep_freed_memory
  mmap_threshold_mb: 32
  trim_threshold_mb: 1024
# oneDNN kernels (one per matrix shape, with its scratch memory) kept at most in each of oneDNN's and ideep's caches,
# instead of 1,024: an occupancy grid's runs go through ever new shapes (nerf_lab/training/allocator.py); null: theirs
onednn_cache: 128
