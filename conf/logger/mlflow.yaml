# MLflow (pip install -e '.[mlflow]'): the scalars, the validation images, the flattened config as params, the final
# metrics, and metrics.json, the test renders and the turntable as artifacts (nerf_lab/training/loggers.py). Offline,
# in a store of the run dir: MLflow 3 refuses its file store (file:./mlruns) unless MLFLOW_ALLOW_FILE_STORE=true and
# recommends a database; SQLite needs no server.
#   mlflow ui --backend-store-uri sqlite:///<run dir>/mlflow.db
mlflow:
  _target_: nerf_lab.training.loggers.mlflow_logger   # Lightning's MLFlowLogger, its run named after the run dir
  run_dir: ${paths.output_dir}
  tracking_uri: sqlite:///${paths.output_dir}/mlflow.db
  artifact_location: ${paths.output_dir}/mlartifacts
  experiment_name: ${task_name}
  run_name: null        # null: the run dir's name (a sweep's job: <sweep stamp>/<job>)
  log_model: false
