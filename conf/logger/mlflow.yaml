# MLflow (pip install -e '.[mlflow]'): the scalars, the validation images, the flattened config as params, the final
# metrics, and metrics.json, the test renders and the turntable as artifacts (nerf_lab/training/loggers.py). Offline,
# in a SQLite store (MLflow 3 refuses its file store, file:./mlruns, unless MLFLOW_ALLOW_FILE_STORE=true, and
# recommends a database; SQLite needs no server): the run dir's, or in a multirun the sweep dir's, shared by its
# runs so that MLflow's UI compares them.
#   mlflow ui --backend-store-uri sqlite:///<run or sweep dir>/mlflow.db
mlflow:
  _target_: nerf_lab.training.loggers.mlflow_logger   # Lightning's MLFlowLogger, its run named after the run dir
  run_dir: ${paths.output_dir}
  tracking_uri: sqlite:///${nerf_lab.sweep_or_run_dir:${paths.output_dir}}/mlflow.db
  artifact_location: ${nerf_lab.sweep_or_run_dir:${paths.output_dir}}/mlartifacts
  experiment_name: ${task_name}
  run_name: null        # null: the run dir's name (a sweep's job: <sweep stamp>/<job>)
  log_model: false
