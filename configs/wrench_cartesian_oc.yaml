# The study's GP_wrench: (q, qdd, effort) -> (fx..tz),
# on Cartesian paths with orientation change (the study's D_CartesianOC):
# 1,000 simulated trajectories (generated into data/cartesian_oc.parquet when missing, a few
# minutes), a random subsample of 70,000 training rows and 2,100 inducing points (3 % of
# the rows, as in the study's Model_10), RBF-ARD kernels, learned noise.
#
# Training (model.variational: conjugate): each epoch 500 NGD + Adam steps teach a small
# model (256 of the inducing points) the kernel, mean and noise; the full model takes them
# and solves q(u) and the noise in closed form over all 70,000 rows. EarlyStopping ends the
# run when the validation RMSE (hp_metric) stops falling. Measured here (2 shared cores):
#   OMP_NUM_THREADS=1 torch-payload fit --config configs/wrench_cartesian_oc.yaml
# not timed on its own: the same sizes as configs/effort_cartesian.yaml, which took 13.7 min
# (2 epochs); the data file is larger (1.17 M rows), which only its loading feels.
# (Adam on the full model, the earlier recipe, took ~13 s a step: ~7.5 h for 30 epochs;
# --model.init_args.variational=adam --trainer.max_epochs=30 still runs it.)
#
# Unlike the study, validation and test are on held-out *trajectories* (split: trajectory).
# For the study's protocol (shuffled rows, labelled val_shuffled_rows/... in the logs) run
#   torch-payload fit --config configs/wrench_cartesian_oc.yaml --data.split=shuffled_rows
# The study's smaller models: --data.subsample=7000 --model.num_inducing=210, and so on.
#
#   torch-payload fit --config configs/wrench_cartesian_oc.yaml
#   torch-payload test --config configs/wrench_cartesian_oc.yaml \
#       --ckpt_path lightning_logs/checkpoints/wrench_cartesian_oc/last.ckpt
# (validate and predict alike; predict writes predictions.parquet into the run's log dir).
# lightning_logs/ is inside --trainer.default_root_dir (default: the working directory).
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  max_epochs: 2
  log_every_n_steps: 20
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: lightning_logs
      name: wrench_cartesian_oc
      default_hp_metric: false  # the module logs hp_metric: its validation RMSE
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: lightning_logs/checkpoints/wrench_cartesian_oc
        filename: "epoch{epoch:03d}"
        auto_insert_metric_name: false
        monitor: hp_metric  # validation RMSE of the first target group, whatever the split
        mode: min
        save_top_k: 1
        save_last: true
        enable_version_counter: false  # a new fit overwrites last.ckpt: one stable path
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: hp_metric
        mode: min
        patience: 1  # an epoch costs minutes here: stop at the first that does not improve
        min_delta: 0.0
model:
  class_path: torch_payload.lightning.WrenchGP
  init_args:
    num_inducing: 2100
    variational: conjugate
    hyper_inducing: 256
    hyper_steps: 500
    hyper_batch_size: 1024
    lr: 0.05
    ngd_lr: 0.1
    white_noise: true
data:
  paths:
    - data/cartesian_oc.parquet
  generate:
    dataset: cartesian_oc
    trajectories: 1000
    seed: 0
  split: trajectory
  val_fraction: 0.1
  test_fraction: 0.1
  subsample: 70000
  batch_size: 1024
  seed: 0
