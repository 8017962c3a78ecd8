"""The rigid-body prior mean: it is the URDF's physics, the GP adds to it on both paths,
it survives a state_dict and a checkpoint, and a feature set without qd is refused."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from torch_payload.datasets import (
    EFFORT_COLUMNS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
    Dataset,
    read_dataset,
    write_dataset,
)
from torch_payload.kinematics import RobotDynamics, SensorKinematics
from torch_payload.models import (
    COULOMB_VELOCITY,
    FeatureSet,
    GPPredictor,
    RigidBodyPrior,
    SerialPredictor,
    resolve_features,
)
from torch_payload.models.prior import DEFAULT_CALIBRATION_TERMS
from torch_payload.rigid_body import predict_wrench

URDF = Path(__file__).resolve().parents[2] / "urdf" / "ur5.urdf"
BATCH_SHAPES = [(), (1,), (20,), (3, 4)]
PHYSICS = {"inputs": ["q", "qd", "qdd"], "targets": ["effort", "wrench"], "name": "physics"}


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    """Small tensors: on a shared machine two intra-op threads made each ELBO step ~50x
    slower (0.8 s instead of 17 ms, measured), with nothing to gain at this size."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def dynamics() -> RobotDynamics:
    return RobotDynamics(URDF)


@pytest.fixture(scope="module")
def prior_sign() -> RigidBodyPrior:
    """All 12 targets, with the URDF's own sign() Coulomb term."""
    return RigidBodyPrior(resolve_features(PHYSICS), URDF, coulomb_velocity=0.0)


def _states(shape: tuple[int, ...], seed: int = 0) -> torch.Tensor:
    """Random joint states ``(*shape, 18)`` = (q, qd, qdd), away from qd = 0."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(*shape, 18, generator=g, dtype=torch.float64)
    return x * torch.tensor([2.0] * 6 + [1.0] * 6 + [3.0] * 6, dtype=torch.float64)


def _xy(ds: Dataset, features: str | dict[str, object]) -> tuple[torch.Tensor, torch.Tensor]:
    fs = resolve_features(features)  # type: ignore[arg-type]
    return (torch.from_numpy(ds.frame[list(fs.inputs)].to_numpy(dtype="float64", copy=True)),
            torch.from_numpy(ds.frame[list(fs.targets)].to_numpy(dtype="float64", copy=True)))


# ---------------------------------------------------------------------- the physics


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_prior_is_the_urdf_model(
    shape: tuple[int, ...], prior_sign: RigidBodyPrior, dynamics: RobotDynamics
) -> None:
    """Against the reference implementations: RobotDynamics.joint_torques (one kinematics
    per link) and SensorKinematics + predict_wrench. Both are float64 and sum the same
    terms in another order; torques reach ~100 N m, so 1e-10 is ~1e-12 relative, 1e4 times
    float64's rounding and far below anything a sensor resolves."""
    x = _states(shape)
    q, qd, qdd = x[..., :6], x[..., 6:12], x[..., 12:]
    out = prior_sign(x)
    assert out.shape == (*shape, 12) and out.dtype == torch.float64
    torch.testing.assert_close(out[..., :6], dynamics.joint_torques(q, qd, qdd),
                               rtol=0, atol=1e-10)
    s = SensorKinematics(URDF)(q, qd, qdd)
    wrench = predict_wrench(dynamics.phi_behind_sensor().phi, s.w, s.al, s.a, s.g)
    torch.testing.assert_close(out[..., 6:], wrench, rtol=0, atol=1e-10)


def test_smoothed_coulomb_and_column_selection(dynamics: RobotDynamics) -> None:
    """The default prior replaces sign(qd) by tanh(qd / v_c); any subset and order of the
    targets picks its columns."""
    fs = resolve_features({"inputs": ["qdd", "q", "qd", "effort_1"], "targets": ["tz", "effort_2"]})
    prior = RigidBodyPrior(fs, URDF)
    x = _states((50,), seed=1)
    q, qd, qdd = x[:, :6], x[:, 6:12], x[:, 12:]
    tau = dynamics.joint_torques(q, qd, qdd, friction=False)
    tau = tau + dynamics.friction * torch.tanh(qd / COULOMB_VELOCITY)
    s = SensorKinematics(URDF)(q, qd, qdd)
    wrench = predict_wrench(dynamics.phi_behind_sensor().phi, s.w, s.al, s.a, s.g)
    x_in = torch.cat((qdd, q, qd, torch.zeros(50, 1, dtype=torch.float64)), -1)
    expected = torch.stack((wrench[:, 5], tau[:, 1]), -1)
    torch.testing.assert_close(prior(x_in), expected, rtol=0, atol=1e-10)


def test_prior_is_the_simulated_gripper_wrench(gripper_only: Dataset) -> None:
    """On noise-free nominal data the simulation is the URDF: the wrench prior is the
    measured wrench. MuJoCo and the prior agree to float64 rounding of ~10 N (1e-14
    measured); 1e-9 N leaves room for another BLAS and is 1e8 below the sensor's noise."""
    x, y = _xy(gripper_only, "wrench_qd")
    prior = RigidBodyPrior(resolve_features("wrench_qd"), URDF)
    torch.testing.assert_close(prior(x), y, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------- the GP with it


@pytest.mark.parametrize("features", ["effort", "wrench_qd"])
def test_untrained_gp_with_zero_residual_predicts_the_physics(
    features: str, gripper_only: Dataset
) -> None:
    """An untrained SVGP's mean is exactly its constant (0): the whitened variational mean
    starts at 0. With targets that *are* the physics (the efforts: the prior's own output,
    since MuJoCo's soft friction differs from the model; the wrench: the measured one), the
    residual's mean is ~1e-14, and both paths give the physics (GPyTorch's in float32 adds
    0 in float32; the prior is added in float64)."""
    x, y = _xy(gripper_only, features)
    gp = GPPredictor(features, 16, prior="rigid_body", urdf=URDF)
    assert gp.prior is not None
    physics = gp.prior(x)
    if features == "effort":
        y = physics.clone()
    gp.initialize(x, y)
    assert float(gp.y_scaler.mean.abs().max()) < 1e-12  # fitted on residuals
    gp.eval()
    torch.testing.assert_close(gp.predict_mean(x[:200]).double(), physics[:200], rtol=0, atol=1e-9)
    torch.testing.assert_close(gp.fast().predict_mean(x), physics, rtol=0, atol=1e-9)
    torch.testing.assert_close(y, physics, rtol=0, atol=1e-9)


def _trained(features: str, ds: Dataset, *, double: bool = True) -> GPPredictor:
    """A GP with the prior after 15 Adam steps, so that its residual mean is not 0."""
    torch.manual_seed(0)
    x, y = _xy(ds, features)
    x, y = x[::4], y[::4]
    gp = GPPredictor(features, 24, prior="rigid_body", urdf=URDF)
    if double:
        gp = gp.double()
    gp.initialize(x, y)
    gp.train()
    opt = torch.optim.Adam(gp.parameters(), lr=0.05)
    for _ in range(15):
        opt.zero_grad()
        (-gp.elbo(x, y, x.shape[0])).backward()
        opt.step()
    return gp.eval()


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_fast_path_equals_gpytorch_with_the_prior(shape: tuple[int, ...],
                                                  gripper_only: Dataset) -> None:
    """float64 model: the fast path is GPyTorch's prediction rearranged (tolerances of the
    SVGP tests, scaled by the residual's std), plus the same float64 prior on both."""
    gp = _trained("effort", gripper_only)
    x, _ = _xy(gripper_only, "effort")
    xs = x[: max(1, int(torch.tensor(shape).prod()))].reshape(*shape, 18)
    mean, var = gp.predict(xs)
    fmean, fvar = gp.fast().predict(xs)
    y_std = gp.y_scaler.std
    assert fmean.shape == (*shape, 6)
    torch.testing.assert_close(fmean, mean, rtol=1e-10, atol=1e-10 * float(y_std.max()))
    assert bool(((fvar - var).abs() <= 1e-8 * y_std**2).all())
    assert gp.prior is not None
    # The GP does add something: the prediction is not the prior alone.
    assert float((fmean - gp.prior(xs)).abs().max()) > 1e-3


def test_serial_fast_path_with_priors(gripper_only: Dataset) -> None:
    """The serial predictor over two prior models: fast (float64) equals GPyTorch."""
    effort, wrench = _trained("effort", gripper_only), _trained("wrench_qd", gripper_only)
    serial = SerialPredictor(effort, wrench)
    sensors = torch.from_numpy(gripper_only.frame[list(SENSOR_COLUMNS)].to_numpy()[::50].copy())
    ref = serial(sensors, variance=False)
    fast = serial.precompute(variance=False)(sensors, variance=False)
    torch.testing.assert_close(fast.wrench, ref.wrench.double(), rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(fast.effort, ref.effort.double(), rtol=1e-9, atol=1e-9)


def test_state_dict_carries_the_prior(gripper_only: Dataset) -> None:
    """A GPPredictor made without a URDF gets the prior's numbers from the state_dict."""
    gp = _trained("wrench_qd", gripper_only, double=False)
    fresh = GPPredictor("wrench_qd", 24, prior="rigid_body")
    assert fresh.prior is not None and not fresh.prior.built and not fresh.fitted
    with pytest.raises(RuntimeError, match="prior is not built"):
        fresh.predict_mean(torch.zeros(1, 24, dtype=torch.float64))
    fresh.load_state_dict(gp.state_dict())
    fresh.eval()
    assert fresh.fitted
    x, _ = _xy(gripper_only, "wrench_qd")
    torch.testing.assert_close(fresh.fast().predict_mean(x[:100]), gp.fast().predict_mean(x[:100]),
                               rtol=0, atol=0)


# ---------------------------------------------------------------------- checkpoints


def test_checkpoint_round_trip_keeps_the_prior(tmp_path: Path, gripper_only: Dataset) -> None:
    """EffortGP(prior="rigid_body") trained for one epoch, saved, loaded in this process:
    hyperparameters, record, prior buffers and predictions are the same."""
    from torch_payload.lightning import CheckpointError, EffortGP, PayloadDataModule

    path = tmp_path / "data.parquet"
    write_dataset(gripper_only.frame, gripper_only.metadata, path, durable=False)
    dm = PayloadDataModule(str(path), split="trajectory", val_fraction=0.25, test_fraction=0.0,
                           batch_size=256, generate_missing=False)
    model = EffortGP(num_inducing=12, prior="rigid_body", plot_trajectory=None)
    trainer = pl.Trainer(accelerator="cpu", devices=1, max_epochs=1, limit_train_batches=3,
                         logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, num_sanity_val_steps=0,
                         default_root_dir=str(tmp_path))
    trainer.fit(model, datamodule=dm)
    ckpt = tmp_path / "effort.ckpt"
    trainer.save_checkpoint(ckpt)

    loaded = EffortGP.load_from_checkpoint(ckpt)
    assert loaded.hparams["prior"] == "rigid_body"
    assert loaded.gp.prior is not None and loaded.gp.prior.built
    assert loaded.gp.prior.robot_hash == dm.robot_hash
    for name, buf in model.gp.prior.state_dict().items():  # type: ignore[union-attr]
        torch.testing.assert_close(loaded.gp.prior.state_dict()[name], buf, rtol=0, atol=0)
    x, _ = _xy(gripper_only, "effort")
    torch.testing.assert_close(loaded.predict(x[:50])[0], model.predict(x[:50])[0],
                               rtol=0, atol=0)
    # Loading it as a model without the prior is refused, not silently mispredicted.
    with pytest.raises(CheckpointError, match="prior 'rigid_body'"):
        EffortGP.load_from_checkpoint(ckpt, prior="none")


# ---------------------------------------------------------------------- refusals


def test_feature_set_without_qd_is_refused() -> None:
    with pytest.raises(ValueError, match=r"lacks input\(s\) \['qd_1'.*'wrench_qd'"):
        GPPredictor("wrench", 8, prior="rigid_body")
    from torch_payload.lightning import WrenchGP

    with pytest.raises(ValueError, match="lacks input"):
        WrenchGP(prior="rigid_body")
    WrenchGP(features="wrench_qd", prior="rigid_body")  # the preset that has qd


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"prior": "newton"}, "prior: expected one of 'none', 'rigid_body'"),
        ({"prior": "none", "urdf": str(URDF)}, "prior='none' does not use it"),
    ],
)
def test_other_refusals(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GPPredictor("effort", 8, **kwargs)  # type: ignore[arg-type]


def test_prior_targets_cover_effort_and_wrench() -> None:
    prior = RigidBodyPrior(resolve_features(PHYSICS))
    assert not prior.built
    assert prior.target_index.tolist() == list(range(12))
    assert prior.feature_set.targets == (*EFFORT_COLUMNS, *WRENCH_COLUMNS)
    with pytest.raises(RuntimeError, match="not set"):
        prior(torch.zeros(18, dtype=torch.float64))


@pytest.mark.parametrize("name", ["effort_cartesian_prior", "wrench_cartesian_prior"])
def test_prior_configs_parse(name: str, capsys: pytest.CaptureFixture[str],
                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The shipped prior configs resolve to a model with the prior (LightningCLI)."""
    import sys

    import yaml

    from torch_payload.lightning import run_cli

    monkeypatch.setattr(sys, "argv", ["torch-payload"])
    config_path = URDF.parents[1] / "configs" / f"{name}.yaml"
    with pytest.raises(SystemExit):
        run_cli(["fit", "--config", str(config_path), "--print_config"])
    config = yaml.safe_load(capsys.readouterr().out)
    args = config["model"]["init_args"]
    assert args["prior"] == "rigid_body"
    features = "wrench_qd" if name.startswith("wrench") else None
    assert args.get("features") == features


# ---------------------------------------------------------------------- calibration


def test_calibrate_recovers_a_units_friction_rotor_inertia_and_gripper() -> None:
    """Targets made by a prior with other joint-level numbers and another gripper (a unit
    that is not its datasheet): calibrate() on a fresh prior finds those numbers back."""
    fs = resolve_features(PHYSICS)
    unit = RigidBodyPrior(fs, URDF)
    with torch.no_grad():
        unit.friction.mul_(1.3)
        unit.damping.mul_(0.7).add_(0.05)
        unit.rotor_inertia.add_(0.02)
        unit.coulomb_velocity.fill_(3e-3)
        unit.phi_gripper.mul_(1.05)
    x = _states((3000,), seed=3)
    x[:500, 6:12] *= 1e-2  # slow rows, where the Coulomb shape shows
    y = unit(x)
    prior = RigidBodyPrior(fs, URDF)
    out = prior.calibrate(x, y)
    assert out["after"]["coulomb_velocity"] == [3e-3] * 6  # type: ignore[index]
    for name in ("friction", "damping", "rotor_inertia", "phi_gripper"):
        torch.testing.assert_close(getattr(prior, name), getattr(unit, name), rtol=1e-7,
                                   atol=1e-9)
    torch.testing.assert_close(prior(x), y, rtol=0, atol=1e-7)
    # a friction that is one tanh comes back as one: its shape's other scales stay zero
    torch.testing.assert_close(prior.friction_shape, torch.zeros_like(prior.friction_shape),
                               rtol=0, atol=1e-7)
    assert prior.calibration is out


def _shaped_unit(fs: object) -> RigidBodyPrior:
    """A unit whose Coulomb friction is not one tanh: the default v_c's f_c (x1.3) plus a
    random N(0, 1) N m coefficient at every other scale of the shape, per joint."""
    unit = RigidBodyPrior(fs, URDF)  # type: ignore[arg-type]
    vk = unit.friction_shape_velocity.tolist()
    shape = torch.zeros_like(unit.friction_shape)
    g = torch.Generator().manual_seed(11)
    for j in range(6):
        for c, v in enumerate(vk):
            if v != float(unit.coulomb_velocity[j]):
                shape[j, c] = float(torch.randn((), generator=g, dtype=torch.float64))
    with torch.no_grad():
        unit.friction.mul_(1.3)
        unit.friction_shape.copy_(shape)
    return unit


def _per_scale(p: RigidBodyPrior) -> torch.Tensor:
    """``(n, K)``: the shape's coefficients with f_c added at the joint's own v_c."""
    own = torch.isclose(p.friction_shape_velocity[None, :], p.coulomb_velocity[:, None])
    assert bool((own.sum(1) == 1).all())
    return p.friction_shape + own * p.friction[:, None]


def test_calibrate_recovers_a_friction_shape_that_is_not_one_tanh() -> None:
    """Oracle: the unit's own torques, made with shape coefficients at every scale but its
    v_c. The default calibration finds them and f_c back; without the shape term (one tanh,
    as before) the same rows leave a residual and a worse prediction on new states."""
    fs = resolve_features("effort")
    unit = _shaped_unit(fs)
    x = _states((4000,), seed=12)
    x[:2000, 6:12] *= 1e-2  # slow rows, where the shape shows
    x[:1000, 6:12] *= 1e-2
    y = unit(x)
    prior = RigidBodyPrior(fs, URDF)
    out = prior.calibrate(x, y)
    assert "friction_shape" in out["terms"]  # type: ignore[operator]
    # each scale's whole coefficient: f_c belongs to the joint's own v_c (which the first,
    # one-tanh stage may pick at another scale than the unit's)
    torch.testing.assert_close(_per_scale(prior), _per_scale(unit), rtol=1e-5, atol=1e-6)
    new = _states((1000,), seed=13)
    new[:, 6:12] *= 3e-3
    one_tanh = RigidBodyPrior(fs, URDF)
    one_tanh.calibrate(x, y, terms=("friction", "rotor_inertia", "offset", "load_friction"))
    assert bool((one_tanh.friction_shape == 0).all())
    with torch.no_grad():
        err = (prior(new) - unit(new)).abs().max()
        err_one = (one_tanh(new) - unit(new)).square().mean().sqrt()
    assert float(err) < 1e-5
    assert float(err_one) > 0.05  # what the shape term is for


def test_a_joint_that_hardly_moves_gets_no_cancelling_shape_coefficients() -> None:
    """Joint 5 turning at micro-radians per second (a wrist on Cartesian paths) with effort
    noise: every tanh(qd / v) is then in its linear range, collinear with qd. The weak
    prior on the Coulomb columns (the joint's effort rms) keeps its coefficients of the
    size of its torques; without it they came out at 1e7, cancelling (live.py's perturbed
    unit)."""
    fs = resolve_features("effort")
    unit = _shaped_unit(fs)
    x = _states((3000,), seed=14)
    x[:1500, 6:12] *= 1e-2
    x[:, 10] *= 1e-6
    g = torch.Generator().manual_seed(15)
    y = unit(x) + 0.01 * torch.randn(3000, 6, generator=g, dtype=torch.float64)
    prior = RigidBodyPrior(fs, URDF)
    prior.calibrate(x, y)
    bound = 3 * float(y[:, 4].square().mean().sqrt())
    assert float(prior.friction_shape[4].abs().max()) < bound
    assert abs(float(prior.friction[4])) < bound
    moving = _states((500,), seed=16)
    moving[:, 6:12] *= 1e-2
    with torch.no_grad():
        e5 = (prior(moving) - unit(moving))[:, 4].square().mean().sqrt()
    assert float(e5) < bound


def test_calibrate_chooses_each_joints_coulomb_velocity() -> None:
    """A unit whose joints' friction goes through zero at different speeds (as MuJoCo's soft
    frictionloss does, and one gear from another): each joint's v_c comes back, with its
    numbers; one v_c for all could not fit them. Before, the candidates were compared by a
    residual that the joint weights made the same for every candidate."""
    fs = resolve_features(PHYSICS)
    unit = RigidBodyPrior(fs, URDF)
    vcs = [3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-2]
    with torch.no_grad():
        unit.friction.mul_(1.3)
        unit.coulomb_velocity.copy_(torch.tensor(vcs, dtype=torch.float64))
    x = _states((3000,), seed=4)
    x[:1500, 6:12] *= 1e-2  # slow rows, where the Coulomb shapes differ
    y = unit(x)
    prior = RigidBodyPrior(fs, URDF)
    out = prior.calibrate(x, y)
    assert out["after"]["coulomb_velocity"] == vcs  # type: ignore[index]
    torch.testing.assert_close(prior.friction, unit.friction, rtol=1e-7, atol=1e-9)
    torch.testing.assert_close(prior(x), y, rtol=0, atol=1e-7)


def test_a_joint_that_never_moved_keeps_its_urdf_terms() -> None:
    """Joint 5 at rest in every training row (qd and qdd exactly 0, as qd from an encoder's q
    gives for a joint that holds still): the rows say nothing of its friction, damping or
    rotor inertia, so it keeps the URDF's, v_c included (before, the solver's rounding on the
    zero columns, scaled to unit norm, came out as coefficients of 1e287); its offset is
    fitted (the unit's: 0), the other joints are recovered as before, and moving joint 5
    later predicts the URDF's torque (the unit's joint 5 is the URDF's but for friction and
    damping, which these rows cannot show)."""
    fs = resolve_features(PHYSICS)
    unit = RigidBodyPrior(fs, URDF)
    with torch.no_grad():
        unit.friction.mul_(1.3)
        unit.damping.mul_(0.7).add_(0.05)
    x = _states((3000,), seed=5)
    x[:500, 6:12] *= 1e-2
    x[:, [10, 16]] = 0.0  # qd_5, qdd_5
    y = unit(x)
    prior = RigidBodyPrior(fs, URDF)
    urdf = RigidBodyPrior(fs, URDF)
    prior.calibrate(x, y)
    for name in ("friction", "damping", "rotor_inertia"):
        got, want = getattr(prior, name), getattr(unit, name)
        assert bool(torch.isfinite(got).all()), name
        assert float(got[4]) == float(getattr(urdf, name)[4]), name  # kept
        keep = [0, 1, 2, 3, 5]
        # (1.3e-6 relative measured: the default's gain column beside them, the unit's
        # gains 1, costs the solve some conditioning)
        torch.testing.assert_close(got[keep], want[keep], rtol=1e-5, atol=1e-7)
    assert prior.calibration is not None and prior.calibration["gain_joints"]
    torch.testing.assert_close(prior.rigid_body_gain, torch.ones(6, dtype=torch.float64),
                               rtol=0, atol=1e-6)
    # (1.8e-6 N m measured on J6, whose gain column is zeroed: rounding of the solve)
    torch.testing.assert_close(prior(x), y, rtol=0, atol=1e-5)
    moving = _states((200,), seed=6)
    with torch.no_grad():
        e5, e5_urdf = prior(moving)[:, 4], urdf(moving)[:, 4]
    torch.testing.assert_close(e5, e5_urdf, rtol=0, atol=1e-6)
    assert float(prior.coulomb_velocity[4]) == float(urdf.coulomb_velocity[4])


def test_a_prior_saved_with_one_coulomb_velocity_loads_it_for_every_joint() -> None:
    """A checkpoint of before the per-joint v_c holds one number: every joint takes it."""
    fs = resolve_features(PHYSICS)
    old = RigidBodyPrior(fs, URDF)
    state = old.state_dict()
    state["coulomb_velocity"] = torch.tensor(3e-3, dtype=torch.float64)
    new = RigidBodyPrior(fs)
    new.load_state_dict(state)
    torch.testing.assert_close(new.coulomb_velocity, torch.full((6,), 3e-3, dtype=torch.float64))
    x = _states((20,), seed=5)
    with torch.no_grad():
        old.coulomb_velocity.fill_(3e-3)
        torch.testing.assert_close(new(x), old(x), rtol=0, atol=0)


def test_calibrated_gp_keeps_its_calibration_in_the_state_dict(gripper_only: Dataset) -> None:
    x, y = _xy(gripper_only, "effort")
    gp = GPPredictor("effort", 16, prior="rigid_body_calibrated", urdf=URDF)
    nominal = RigidBodyPrior(gp.feature_set, URDF)
    gp.initialize(x, y)
    assert gp.prior is not None and gp.prior.calibration is not None
    assert not torch.equal(gp.prior.friction, nominal.friction)
    fresh = GPPredictor("effort", 16, prior="rigid_body_calibrated")
    fresh.load_state_dict(gp.state_dict())
    assert fresh.prior is not None
    torch.testing.assert_close(fresh.prior.friction, gp.prior.friction, rtol=0, atol=0)
    # a rebuild is the URDF's physics again, whole (v_c included)
    fresh.prior.build(URDF)
    torch.testing.assert_close(fresh.prior(x), nominal(x), rtol=0, atol=0)
    assert fresh.prior.calibration is None


def test_calibration_generalises_on_a_simulated_unit(tmp_path: Path) -> None:
    """Oracle: MuJoCo's perturbed unit (friction x0.7-1.5, Stribeck, ripple, another
    gripper). Calibrated on three trajectories, the prior predicts a fourth, unseen one
    better than the datasheet's numbers, and the gripper's mass comes out closer to the
    unit's true one (metadata) than the datasheet's. The F/T drift is left out here
    (``plant_without``): a constant offset is fitted, a drift is not; and so are the drive
    gains, which the prior does not model: since the unit's gains are off by up to 17 %
    (as on the real UR10e, ``sim.plant``), they dominate every joint's error."""
    from torch_payload.sim import GenerationConfig, generate_dataset

    path = tmp_path / "unit.parquet"
    generate_dataset(GenerationConfig(dataset="cartesian_oc", trajectories=4, seed=11,
                                      plant="perturbed", plant_seed=5,
                                      plant_without=("ft_drift", "motor_gain")), path,
                     progress=False)
    ds = read_dataset(path)
    fs = resolve_features(PHYSICS)
    tid = ds.frame["trajectory_id"].to_numpy()
    x = torch.from_numpy(ds.frame[list(fs.inputs)].to_numpy(dtype="float64", copy=True))
    y = torch.from_numpy(ds.frame[list(fs.targets)].to_numpy(dtype="float64", copy=True))
    train, test = torch.from_numpy(tid < 3), torch.from_numpy(tid == 3)
    nominal = RigidBodyPrior(fs, URDF)
    prior = RigidBodyPrior(fs, URDF)
    prior.calibrate(x[train], y[train])
    with torch.no_grad():
        err_cal = (prior(x[test]) - y[test])[:, :6].pow(2).mean(0).sqrt()
        err_nom = (nominal(x[test]) - y[test])[:, :6].pow(2).mean(0).sqrt()
    # the links stay the URDF's (+-10 % masses on the unit) and the motor gains are not
    # modelled, so not every joint improves; all together they do (measured 0.82)
    assert float(err_cal.norm()) < 0.9 * float(err_nom.norm()), (err_cal, err_nom)
    true_mass = float(ds.metadata.phi_gripper[0])  # type: ignore[index]
    assert abs(float(prior.phi_gripper[0]) - true_mass) < abs(
        float(nominal.phi_gripper[0]) - true_mass)
    assert abs(float(prior.phi_gripper[0]) - true_mass) < 0.01 * true_mass


def test_calibrate_refuses_part_of_the_wrench() -> None:
    fs = resolve_features({"inputs": ["q", "qd", "qdd"], "targets": ["fx", "fy"]})
    prior = RigidBodyPrior(fs, URDF)
    x = _states((50,))
    with pytest.raises(ValueError, match="calibrate: the gripper needs all six wrench"):
        prior.calibrate(x, torch.zeros(50, 2, dtype=torch.float64))


def test_calibrate_recovers_offsets_load_friction_and_links() -> None:
    """A unit with current-sensor offsets and friction growing with the carried torque
    (the default terms), and one with other links than its URDF's (``links``):
    calibrate() predicts their efforts exactly and finds the per-joint numbers back.
    (Both at once is not linear, the load friction's |tau_rb| then depends on the links; two
    passes approximate it.) Tolerances: float64 least squares of ~3,000 x 6 rows with
    columns over 4 decades (~1e-9 relative)."""
    fs = resolve_features("effort")
    x = _states((3000,), seed=5)
    x[:500, 6:12] *= 1e-2
    unit = RigidBodyPrior(fs, URDF)
    with torch.no_grad():
        unit.effort_offset.copy_(torch.tensor([0.5, -1.0, 0.3, 0.1, -0.05, 0.02]))
        unit.load_friction.copy_(torch.tensor([0.0, 0.06, 0.07, 0.02, 0.0, 0.0]))
        unit.friction.mul_(1.2)
    y = unit(x)
    prior = RigidBodyPrior(fs, URDF)
    prior.calibrate(x, y)
    torch.testing.assert_close(prior(x), y, rtol=0, atol=1e-7 * float(y.abs().max()))
    for name in ("effort_offset", "load_friction", "friction"):
        torch.testing.assert_close(getattr(prior, name), getattr(unit, name), rtol=0,
                                   atol=1e-6)
    links = RigidBodyPrior(fs, URDF)
    with torch.no_grad():
        links.phi_links.mul_(1.0 + 0.1 * torch.sin(torch.arange(60.0)).reshape(6, 10))
    y = links(x)
    prior = RigidBodyPrior(fs, URDF)
    out = prior.calibrate(x, y, terms=("friction", "rotor_inertia", "offset", "links"))
    assert out["link_parameters"]  # some combinations fitted
    torch.testing.assert_close(prior(x), y, rtol=0, atol=1e-7 * float(y.abs().max()))
    plain = RigidBodyPrior(fs, URDF)
    plain.calibrate(x, y)  # without the links the error stays
    assert float((plain(x) - y).abs().max()) > 1e3 * float((prior(x) - y).abs().max())


def test_a_prior_saved_before_offsets_load_friction_and_shape_loads() -> None:
    fs = resolve_features("effort")
    prior = RigidBodyPrior(fs, URDF)
    state = {k: v for k, v in prior.state_dict().items()
             if k not in ("effort_offset", "load_friction", "friction_shape",
                          "friction_shape_velocity")}
    fresh = RigidBodyPrior(fs)
    fresh.load_state_dict(state)
    x = _states((7,))
    torch.testing.assert_close(fresh(x), prior(x), rtol=0, atol=0)


def test_calibrate_refuses_unknown_terms() -> None:
    prior = RigidBodyPrior(resolve_features("effort"), URDF)
    x = _states((50,))
    with pytest.raises(ValueError, match=r"terms: unknown \['gears'\]"):
        prior.calibrate(x, torch.zeros(50, 6, dtype=torch.float64), terms=("gears",))


def _perturbed_unit_split(tmp_path: Path, plant_seed: int, without: tuple[str, ...]
                          ) -> tuple[Dataset, FeatureSet, torch.Tensor, torch.Tensor,
                                     torch.Tensor, torch.Tensor]:
    """A noise-free ``cartesian_oc`` recording (4 trajectories) of the perturbed unit
    ``plant_seed`` with the effects ``without`` left out: the dataset, effort features,
    x, y and the masks of trajectories 0-2 (train) and 3 (test)."""
    from torch_payload.sim import GenerationConfig, generate_dataset

    path = tmp_path / "unit.parquet"
    generate_dataset(GenerationConfig(
        dataset="cartesian_oc", trajectories=4, seed=11, plant="perturbed",
        plant_seed=plant_seed, plant_without=without), path, progress=False)
    ds = read_dataset(path)
    fs = resolve_features({"inputs": ["q", "qd", "qdd"], "targets": ["effort"]})
    tid = ds.frame["trajectory_id"].to_numpy()
    x = torch.from_numpy(ds.frame[list(fs.inputs)].to_numpy(dtype="float64", copy=True))
    y = torch.from_numpy(ds.frame[list(fs.targets)].to_numpy(dtype="float64", copy=True))
    return ds, fs, x, y, torch.from_numpy(tid < 3), torch.from_numpy(tid == 3)


def test_calibrate_gain_finds_the_simulated_units_drive_gains(tmp_path: Path) -> None:
    """Oracle: MuJoCo's perturbed unit 6 with its drive gains (``sim.plant``: the recorded
    effort is the gain times the joint torque; J2 0.917, J3 1.142) and its friction, the
    other effects left out, noise-free. With ``gain`` the calibration finds the shoulder's
    and elbow's gains (the joints whose rigid-body torque is most of their effort, named
    in ``gain_joints``; not the base's nor the last wrist's), keeps the others' at 1, and
    predicts an unseen trajectory better on J2 and J3; the state_dict of a prior without
    the buffer loads with gains 1."""
    ds, fs, x, y, train, test = _perturbed_unit_split(
        tmp_path, 6, ("ft_drift", "ripple", "stribeck", "load_friction", "links", "gripper"))
    plain, gained = RigidBodyPrior(fs, URDF), RigidBodyPrior(fs, URDF)
    plain.calibrate(x[train], y[train],
                    terms=tuple(t for t in DEFAULT_CALIBRATION_TERMS if t != "gain"))
    out = gained.calibrate(x[train], y[train], terms=(*DEFAULT_CALIBRATION_TERMS, "gain"))
    true = ds.metadata.extra["plant_true"]["torque_gain"]
    fitted = list(out["gain_joints"])  # type: ignore[call-overload]
    assert {2, 3} <= set(fitted) and not {1, 6} & set(fitted), fitted
    for j in range(6):
        got = float(gained.rigid_body_gain[j])
        if j + 1 in fitted:
            assert abs(got - true[j]) < 0.01, (j, gained.rigid_body_gain, true)
        else:
            assert got == 1.0
    assert plain.rigid_body_gain.tolist() == [1.0] * 6
    with torch.no_grad():
        err_plain = (plain(x[test]) - y[test]).pow(2).mean(0).sqrt()
        err_gain = (gained(x[test]) - y[test]).pow(2).mean(0).sqrt()
    assert bool((err_gain[1:3] < 0.7 * err_plain[1:3]).all()), (err_gain, err_plain)
    state = {k: v for k, v in gained.state_dict().items() if k != "rigid_body_gain"}
    old = RigidBodyPrior(fs)
    old.load_state_dict(state)
    assert old.rigid_body_gain.tolist() == [1.0] * 6


def test_calibrate_ripple_finds_the_simulated_units_torque_ripple(tmp_path: Path) -> None:
    """Oracle: MuJoCo's perturbed unit with its torque ripple (``sim.plant``: per joint two
    harmonics of the motor angle, 101 q, each a fraction of the rated torque, acting on
    the joint and not seen in the current, so the recorded effort carries minus it) and
    its friction; its other effects left out. With ``ripple`` the calibration finds each
    shoulder and elbow joint's components, amplitude and phase (the unit's metadata), and
    predicts an unseen trajectory better; without it the ripple stays in the residual."""
    from torch_payload.sim import RobotDescription
    from torch_payload.sim.plant import GEAR_RATIO

    ds, fs, x, y, train, test = _perturbed_unit_split(
        tmp_path, 5, ("ft_drift", "motor_gain", "stribeck", "load_friction", "links",
                      "gripper"))
    terms = ("friction", "rotor_inertia", "offset", "friction_shape")
    plain, rippled = RigidBodyPrior(fs, URDF), RigidBodyPrior(fs, URDF)
    plain.calibrate(x[train], y[train], terms=terms)
    out = rippled.calibrate(x[train], y[train], terms=(*terms, "ripple"))
    assert "ripple" in out["after"]  # type: ignore[operator]
    with torch.no_grad():
        err_plain = (plain(x[test]) - y[test]).pow(2).mean(0).sqrt()
        err_ripple = (rippled(x[test]) - y[test]).pow(2).mean(0).sqrt()
    unit = ds.metadata.extra["plant_true"]
    rated = torch.tensor(RobotDescription.load(None).array("effort"), dtype=torch.float64)
    amp = torch.tensor(unit["ripple_fraction"], dtype=torch.float64) * rated[:, None]
    phase = torch.tensor(unit["ripple_phase"], dtype=torch.float64)
    freqs = rippled.ripple_frequency.tolist()
    for j in range(3):  # the big joints: 0.1-0.5 N m per component against their friction
        true_h = [freqs.index(h * GEAR_RATIO) for h in unit["ripple_harmonic"][j]]
        for k, h in enumerate(true_h):
            # -A sin(w q + p) = a sin(w q) + b cos(w q) with a = -A cos p, b = -A sin p
            want = torch.stack((-amp[j, k] * phase[j, k].cos(), -amp[j, k] * phase[j, k].sin()))
            assert float((rippled.ripple[j, h] - want).norm()) < 0.15 * float(amp[j, k]) + 0.02, \
                (j, h, rippled.ripple[j, h], want)
        assert float(err_ripple[j]) < 0.6 * float(err_plain[j]), (j, err_ripple, err_plain)
        # the other harmonics stay well below the true ones
        others = [float(rippled.ripple[j, h].norm()) for h in range(len(freqs))
                  if h not in true_h]
        assert max(others) < 0.2 * float(amp[j].min()) + 0.02, (j, others, amp[j])
