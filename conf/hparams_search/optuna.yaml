# @package _global_
# A hyper-parameter search by Optuna (hydra-optuna-sweeper: pip install -e '.[optuna]'): each trial trains
# for the same wall-clock budget and returns its test PSNR (train.py), which the study maximises.
#   python train.py -m hparams_search=optuna [hydra.sweeper.n_trials=20] [hydra/launcher=joblib]
# The study lives in multiruns/optuna/<study_name>/optuna.db; the same command again resumes it (each
# invocation adds n_trials trials, in a sweep dir of its own beside the database); another
# hydra.sweeper.study_name starts a new one. Report: python -m nerf_lab.tools.report multiruns/optuna/<study_name>/*/
# A failed trial (train.py returns None; its metrics.json says why) is marked FAIL in the study and the
# search goes on; a sweep ends with an error only when no trial of its study has completed at all.
defaults:
  - override /hydra/sweeper: optuna

# every trial gets the same wall-clock budget for fit (DD:HH:MM:SS); the step limit is out of reach and the
# lr decay follows the clock (as in experiment=budget), so a run the clock stops has decayed all the same
trainer:
  max_steps: 1000000
  max_time: 00:00:05:00
scheduler:
  time_budget: ${trainer.max_time}

hydra:
  sweep:
    dir: multiruns/optuna/${hydra.sweeper.study_name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  callbacks:
    optuna_storage:   # SQLite makes the database file but not its dir: made before the sweeper opens it
      _target_: nerf_lab.training.launchers.OptunaStorageDir
  sweeper:
    direction: maximize          # train.py returns the run's test PSNR
    study_name: nerf_psnr
    # the study's trials, shared by every invocation of this study (load_if_exists: it resumes)
    storage: sqlite:///multiruns/optuna/${hydra.sweeper.study_name}/optuna.db
    n_trials: 20                 # trials this invocation adds
    # trials asked for (and launched) at once: 1 for the sequential basic launcher; with a parallel
    # launcher set it to hydra.launcher.n_jobs (TPE learns from a batch only once the whole batch is done)
    n_jobs: 1
    # failures / trials in a batch above this stop the sweep; 1.0: a failed trial never stops the search
    max_failure_rate: 1.0
    sampler:
      # no seed: a resumed study must not replay the random start-up trials of its first invocation
      seed: null
    # Hydra's sweep grammar: interval(lo, hi) a float, tag(log, ...) log-uniform, choice(...) categorical.
    # A value given on the command line (model.n_fine=64) fixes that key for every trial.
    params:
      model.lr: tag(log, interval(1e-3, 2e-2))
      model.n_coarse: choice(16, 32, 64)
      model.n_fine: choice(32, 64, 128)
      model.field.width: choice(64, 128, 256)
