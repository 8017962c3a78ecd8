"""The learned effort route on a robot without an F/T sensor, on simulated data.

What ``benchmarks/real_ur10e_gp.py`` does with a real UR10e, on the simulator's perturbed
unit (a robot that is not its URDF: friction, rotor inertia, links, gripper): excitation
recordings stripped to joint efforts as an importer writes them (``--no-wrench``), an
``EffortGP`` with the calibrated prior fitted through the Trainer on whole runs, and the
payload isolated through it on a loaded twin of a run it never saw (same motion, a known
box): measured efforts minus the model's robot-alone prediction, regressed on the payload
joint-torque regressor. It reads no real-robot recording: it makes its own data.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from torch_payload.datasets import read_dataset
from torch_payload.lightning import EffortGP, PayloadDataModule
from torch_payload.models import RigidBodyPrior, resolve_features
from torch_payload.signal import lowpass
from torch_payload.sim import GenerationConfig

from .conftest import quiet_trainer

URDF = Path(__file__).resolve().parents[2] / "urdf" / "ur5.urdf"
#: the unit; its drive gains (up to 17 % off, as the real UR10e's before the controller's
#: constants) and the F/T drift (no F/T here) are left out: a real import fits the gains
#: from the controller (``--torque-constants controller``), which the simulator has not
PLANT = {"plant": "perturbed", "plant_seed": 2, "plant_without": ("motor_gain", "ft_drift")}
BOX = "box:mass=1.5,size=0.1x0.1x0.1"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory,
         effort_only: Callable[[GenerationConfig, Path], Path]) -> dict[str, Path]:
    """Three robot-alone runs (seeds 1-3) and the loaded twin of run 3, 8 s each."""
    d = tmp_path_factory.mktemp("effort_only")
    out = {}
    for seed in (1, 2, 3):
        out[f"alone{seed}"] = effort_only(GenerationConfig(
            dataset="excitation", trajectories=1, seed=seed, noise="realistic",
            excitation_duration=8.0, **PLANT), d / f"alone{seed}.parquet")  # type: ignore[arg-type]
    out["loaded3"] = effort_only(GenerationConfig(
        dataset="excitation", trajectories=1, seed=3, noise="realistic", payload=BOX,
        excitation_duration=8.0, **PLANT), d / "loaded3.parquet")  # type: ignore[arg-type]
    return out


def _xy(path: Path) -> tuple[torch.Tensor, torch.Tensor, float]:
    ds = read_dataset(path)
    fs = resolve_features("effort")
    x = torch.from_numpy(ds.frame[list(fs.inputs)].to_numpy("float64", copy=True))
    y = torch.from_numpy(ds.frame[list(fs.targets)].to_numpy("float64", copy=True))
    return x, y, float(ds.metadata.sample_rate_hz)


def _payload_mass(tau: torch.Tensor, x: torch.Tensor, prior: RigidBodyPrior,
                  rate: float) -> float:
    """Mass and first moment from the payload's joint torques ``tau: (N, 6)`` by least
    squares on the payload regressor, both low-passed at 10 Hz (as ``identify``); the
    first and last second (the filter's edges) left out."""
    Y = prior.payload_regressor(x[:, :6], x[:, 6:12], x[:, 12:])[..., :4]
    Yf, yf = lowpass(Y, rate, 10.0, axis=0), lowpass(tau, rate, 10.0, axis=0)
    m = int(rate)
    Yf, yf = Yf[m:-m], yf[m:-m]
    w = 1.0 / yf.std(0)  # the joints' torques differ by 10-100x
    sol = torch.linalg.lstsq((Yf * w[None, :, None]).reshape(-1, 4),
                             (yf * w).reshape(-1, 1)).solution[:, 0]
    return float(sol[0])


def test_calibrated_effort_gp_on_effort_only_runs_isolates_a_payload(
        runs: dict[str, Path], tmp_path: Path) -> None:
    dm = PayloadDataModule([str(runs["alone1"]), str(runs["alone2"])], split="file",
                           val_fraction=0.0, test_fraction=0.0, batch_size=256, seed=0)
    model = EffortGP(num_inducing=32, lr=0.02, prior="rigid_body_calibrated",
                     plot_trajectory=None)
    trainer = quiet_trainer(tmp_path, max_steps=30, limit_val_batches=0)
    trainer.fit(model, datamodule=dm)
    model.eval()
    prior = model.gp.prior
    assert prior is not None and prior.calibration is not None
    # fitted to the unit: its friction and offsets are not the URDF's zeros
    assert float(prior.load_friction.abs().max()) > 0
    nominal = RigidBodyPrior(model.feature_set, URDF)

    # the unseen run: the calibrated GP predicts it better than the URDF's physics alone
    x3, y3, rate = _xy(runs["alone3"])
    with torch.no_grad():
        err_gp = (model.predict(x3)[0] - y3).square().mean(0).sqrt()
        err_urdf = (nominal(x3) - y3).square().mean(0).sqrt()
    assert float(err_gp.norm()) < 0.7 * float(err_urdf.norm()), (err_gp, err_urdf)

    # its loaded twin: measured minus the model's robot alone is the payload's torques
    xl, yl, rate = _xy(runs["loaded3"])
    truth = float(read_dataset(runs["loaded3"]).metadata.phi_payload[0])  # type: ignore[index]
    with torch.no_grad():
        mass_gp = _payload_mass(yl - model.predict(xl)[0], xl, prior, rate)
        mass_urdf = _payload_mass(yl - nominal(xl), xl, nominal, rate)
        mass_free = _payload_mass(y3 - model.predict(x3)[0], x3, prior, rate)
    assert truth == pytest.approx(1.5)
    # the learned model isolates the box better than the URDF does; within 20 %: the unit's
    # links (masses up to 10 % off the URDF's) stay the URDF's in the prior and 16 s of
    # training motion do not teach the GP all of them (measured: +11 %, the URDF +26 %).
    # The unseen run without the box weighs little (measured 0.14 kg).
    assert abs(mass_gp - truth) < abs(mass_urdf - truth), (mass_gp, mass_urdf)
    assert abs(mass_gp - truth) < 0.2 * truth, mass_gp
    assert abs(mass_free) < 0.1 * truth, mass_free
