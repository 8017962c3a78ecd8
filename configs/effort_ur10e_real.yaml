# GP_effort of a real UR10e: (q, qd, qdd) -> the six joint efforts of the robot alone, on
# the bare urdf/ur10e.urdf from base to tool0 (no F/T sensor: the recordings hold joint
# currents only). The files are not part of the project; import them first (the real
# recordings of ../shared/reference/real_ur10e/, or your own runs of a UR e-Series:
# headerless 31-column CSV, UR's RTDE fields; see README "A real UR e-Series"):
#
#   COLS="header=none,t=1,q=2:3:4:5:6:7,qd=8:9:10:11:12:13,effort=14:15:16:17:18:19,\
#   target_current=20:21:22:23:24:25,target_moment=26:27:28:29:30:31"
#   for f in ../shared/reference/real_ur10e/unloaded/*.csv \
#            ../shared/reference/real_ur10e/pair_2805g/*.csv; do
#     torch-payload import --format wide --columns "$COLS" --torque-constants controller \
#         --no-wrench --robot urdf/ur10e.urdf --base-frame base --sensor-frame tool0 \
#         --input $f --out data/real_ur10e/$(basename $f .csv).parquet
#   done
#
# (or: python benchmarks/real_ur10e_gp.py --import-only, which runs the same imports).
# Then, with each prior (none, rigid_body, rigid_body_calibrated):
#
#   torch-payload fit --config configs/effort_ur10e_real.yaml \
#       --model.init_args.prior rigid_body_calibrated
#   torch-payload test --config configs/effort_ur10e_real.yaml \
#       --model.init_args.prior rigid_body_calibrated \
#       --ckpt_path lightning_logs/checkpoints/effort_ur10e_real/last.ckpt
#
# (a fit of another prior overwrites last.ckpt: set --trainer.default_root_dir per prior to
# keep each). The split is by file: each imported file is one run of the robot, and the
# validation (1) and test (2) runs are never seen in training (5 runs, ~17,700 rows at
# 100 Hz). The payload-free runs only: the pair's unloaded run is the robot-alone twin of the
# loaded one, which benchmarks/real_ur10e_gp.py keeps out of training to isolate the payload
# through the model. rigid_body_calibrated fits each joint's friction (viscous, Coulomb
# smoothed, its shape through zero speed at six more speed scales, and Coulomb growing with
# the carried torque), rotor inertia, offset and, on J2 and J3, a factor on the rigid-body
# torque (the drive gain's error) to the training rows before the GP learns the rest
# (torch_payload/models/prior.py).
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  max_epochs: 30
  log_every_n_steps: 10
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: lightning_logs
      name: effort_ur10e_real
      default_hp_metric: false  # the module logs hp_metric: its validation RMSE
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: lightning_logs/checkpoints/effort_ur10e_real
        filename: "epoch{epoch:03d}"
        auto_insert_metric_name: false
        monitor: hp_metric
        mode: min
        save_top_k: 1
        save_last: true
        enable_version_counter: false
model:
  class_path: torch_payload.lightning.EffortGP
  init_args:
    num_inducing: 256
    lr: 0.02
    white_noise: true
    prior: rigid_body_calibrated
    # The likelihood noise learnt on the training runs is smaller than the error on another
    # run (0.72-0.81 of unseen samples inside 2 sigma before). At every validation the std is
    # scaled per joint so that the 95 % quantile of the validation run's |residual| / std is
    # 1.96 (never below 1); the checkpoint keeps the scale (gp.variance_scale) and every std
    # it predicts uses it. The file split makes the validation a whole run never trained on.
    calibrate_std: true
data:
  paths:
    - data/real_ur10e/ur-20_02_05-20sec_12harm.parquet
    - data/real_ur10e/ur-20_02_05-20sec_8harm.parquet
    - data/real_ur10e/ur-20_02_06-20sec_10harm.parquet
    - data/real_ur10e/ur-20_02_06-20sec_5harm.parquet
    - data/real_ur10e/ur-20_02_10-20sec_7harm.parquet
    - data/real_ur10e/ur-20_02_10-30sec_12harm.parquet
    - data/real_ur10e/ur-20_02_12-40sec_12harm.parquet
    - data/real_ur10e/ur-20_02_12-50sec_12harm.parquet
  generate_missing: false  # recordings of a real robot cannot be simulated: import them
  robot: urdf/ur10e.urdf
  base_frame: base
  sensor_frame: tool0
  split: file
  val_fraction: 0.125
  test_fraction: 0.25
  batch_size: 1024
  seed: 0
