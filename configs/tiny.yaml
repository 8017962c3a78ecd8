# A seconds-long run for tests and smoke checks: 6 short simulated trajectories (generated
# into data/tiny.parquet when missing), 16 inducing points, 2 epochs of 3 batches.
#   torch-payload fit --config configs/tiny.yaml
# Measured here (2 shared cores, load average 4.4, OMP_NUM_THREADS=1, data present):
# 35 s wall, 13 s CPU, most of it Python's imports.
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 2
  limit_train_batches: 3
  num_sanity_val_steps: 0
  log_every_n_steps: 1
  enable_progress_bar: false
  enable_model_summary: false
  logger:  # Lightning's default (<default_root_dir>/lightning_logs/version_N), without hp_metric -1
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: .
      name: lightning_logs
      default_hp_metric: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
model:
  class_path: torch_payload.lightning.EffortGP
  init_args:
    num_inducing: 16
    lr: 0.05
data:
  paths:
    - data/tiny.parquet
  generate:
    dataset: cartesian
    trajectories: 6
    chain_length: 6
    seed: 0
  split: trajectory
  val_fraction: 0.2
  test_fraction: 0.2
  subsample: 1000
  batch_size: 256
  seed: 0
