# MLflow on the embedded store (sqlite:///outputs/mlflow.db) unless MLFLOW_TRACKING_URI or tracking.tracking_uri is set.
defaults:
  - schema
  - _self_
