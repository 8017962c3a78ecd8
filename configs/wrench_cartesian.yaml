# The study's GP_wrench: (q, qdd, effort) -> (fx..tz),
# on Cartesian paths without orientation change (the study's D_Cartesian):
# 1,000 simulated trajectories (generated into data/cartesian.parquet when missing, a few
# minutes), a random subsample of 70,000 training rows and 2,100 inducing points (3 % of
# the rows, as in the study's Model_10), RBF-ARD kernels, learned noise.
#
# Training (model.variational: conjugate): each epoch 500 NGD + Adam steps teach a small
# model (256 of the inducing points) the kernel, mean and noise; the full model takes them
# and solves q(u) and the noise in closed form over all 70,000 rows. EarlyStopping ends the
# run when the validation RMSE (hp_metric) stops falling. Measured here (2 shared cores):
#   OMP_NUM_THREADS=1 torch-payload fit --config configs/wrench_cartesian.yaml
# 18.0 min wall (1,082 s), 13.8 min CPU (827 s): over the 15 min, with two benchmark runs
# of ours beside it for its first 10 min (load average 1.8-3.4); 2 epochs; validation
# force RMSE 0.0144 -> 0.0125 N (R^2 0.912 -> 0.933), torque R^2 0.924 -> 0.944, still
# falling at the 2nd epoch (--trainer.max_epochs=4: ~7 min more an epoch).
# (Adam on the full model, the earlier recipe, took ~13 s a step: ~7.5 h for 30 epochs;
# --model.init_args.variational=adam --trainer.max_epochs=30 still runs it.)
#
# Unlike the study, validation and test are on held-out *trajectories* (split: trajectory).
# For the study's protocol (shuffled rows, labelled val_shuffled_rows/... in the logs) run
#   torch-payload fit --config configs/wrench_cartesian.yaml --data.split=shuffled_rows
# The study's smaller models: --data.subsample=7000 --model.num_inducing=210, and so on.
#
#   torch-payload fit --config configs/wrench_cartesian.yaml
#   torch-payload test --config configs/wrench_cartesian.yaml \
#       --ckpt_path lightning_logs/checkpoints/wrench_cartesian/last.ckpt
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
      name: wrench_cartesian
      default_hp_metric: false  # the module logs hp_metric: its validation RMSE
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: lightning_logs/checkpoints/wrench_cartesian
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
    - data/cartesian.parquet
  generate:
    dataset: cartesian
    trajectories: 1000
    seed: 0
  split: trajectory
  val_fraction: 0.1
  test_fraction: 0.1
  subsample: 70000
  batch_size: 1024
  seed: 0
