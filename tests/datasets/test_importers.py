"""``torch-payload import``: RTDE, ROS long-form and wide CSV recordings to the schema.

Ground truth comes from the simulator: a short excitation with and without a payload,
recorded at 500 Hz, is written out the way each source would log it (joint states at
125 Hz, the F/T sensor at 250 Hz on sample instants 2 ms off the joint-state ones, rests
before and after the motion, absolute clocks, units and signs of the source), imported
back, and identified. The files are small and made by the tests themselves.

Tolerances. The simulation is noise-free; what the import adds is the wrench's linear
interpolation between samples 4 ms apart (error at most h^2/8 |f''|: below 1 mN for most
samples, up to ~0.2 N at the few velocity reversals where joint friction jerks the arm),
the rests spliced onto the motion and the derived qdd, which identify_payload recomputes
anyway with the same filter. So the imported data must meet the same noise-free targets as
the simulator's own files with the default 10 Hz filter (tests/test_identify.py): mass
0.1 %, centre of mass 0.5 mm, inertia 2 %. (Measured: see the report of this change.)
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from torch_payload.cli.importing import add_import_parser, run_import
from torch_payload.constants import GRAVITY
from torch_payload.datasets import (
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    WRENCH_COLUMNS,
    Dataset,
    DatasetError,
    read_dataset,
    robot_hash,
)
from torch_payload.datasets.importers import (
    ColumnMapping,
    ImportOptions,
    build_dataset,
    read_ros_joint_states_csv,
    read_rtde_csv,
    read_wide_csv,
    read_wrench_csv,
    urdf_joint_names,
    write_import,
)
from torch_payload.kinematics import SensorKinematics
from torch_payload.rigid_body import InertialParameters, regressor
from torch_payload.sim import GenerationConfig, default_urdf_path, generate_dataset
from torch_payload.usecases.identify import identify_payload, parameter_errors
from torch_payload.usecases.wrench_frames import tcp_wrench_to_sensor, wrench_sign_check

URDF = default_urdf_path()
KIN = SensorKinematics(URDF)
SIM_RATE = 500.0  # simulator recording rate [Hz]; every stream is a decimation of it
JOINT_STEP = 4  # joint states at 125 Hz
WRENCH_STEP, WRENCH_PHASE = 2, 1  # wrench at 250 Hz, 2 ms after the joint-state instants
REST_S = 1.5  # stillness before and after the motion [s]
T0 = 5123.25  # the controller's clock at the first sample [s]
EPOCH = 1_700_000_000.0  # a ROS clock [s]
TORQUE_K = np.array([13.1, 13.2, 9.4, 4.5, 4.6, 4.7])  # made-up constants [N m/A]
ROS_ORDER = ["elbow_joint", "finger_joint", "shoulder_lift_joint", "shoulder_pan_joint",
             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]  # alphabetical, + a finger
TARGETS = {"mass_error_pct": 0.1, "com_error_mm": 0.5, "inertia_error_pct": 2.0}


# --------------------------------------------------------------------------- ground truth


@dataclasses.dataclass
class Truth:
    """A continuous noise-free recording on the simulator's 500 Hz grid."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    wrench: np.ndarray  # sensor on body, MF
    phi_payload: tuple[float, ...] | None
    raw: Dataset | None = None  # the simulator's file

    def joints(self) -> slice:
        return slice(0, None, JOINT_STEP)

    def wrenches(self) -> slice:
        return slice(WRENCH_PHASE, None, WRENCH_STEP)


def _static_wrench(q: np.ndarray, phi: torch.Tensor) -> np.ndarray:
    """(6,) the wrench at rest at q: Newton–Euler with w = al = a = 0 (exactly what the
    noise-free simulator records for a body at rest)."""
    R, _ = KIN.pose(torch.tensor(q, dtype=torch.float64))
    g = R.T @ torch.tensor([0.0, 0.0, -GRAVITY], dtype=torch.float64)
    zero = torch.zeros(3, dtype=torch.float64)
    return (regressor(zero, zero, zero, g) @ phi).numpy()


def _truth(ds: Dataset, rest_s: float = REST_S) -> Truth:
    """The recording with REST_S of stillness before and after: q held, qd = 0, the static
    wrench of gripper + payload (the simulator's first and last samples are not at rest:
    the excitation starts and ends with a non-zero acceleration). Efforts at rest repeat the
    first and last samples (they are not used to identify here)."""
    f = ds.frame
    md = ds.metadata
    assert md.phi_gripper is not None
    phi = torch.tensor(md.phi_gripper, dtype=torch.float64)
    if md.phi_payload is not None:
        phi = phi + torch.tensor(md.phi_payload, dtype=torch.float64)
    pad = round(rest_s * SIM_RATE)
    q = f[Q_COLUMNS].to_numpy()

    def padded(x: np.ndarray, head: np.ndarray, tail: np.ndarray) -> np.ndarray:
        return np.vstack((np.repeat(head[None], pad, 0), x, np.repeat(tail[None], pad, 0)))

    zero = np.zeros(6)
    effort = f[EFFORT_COLUMNS].to_numpy()
    n = len(f) + 2 * pad
    return Truth(t=np.arange(n) / SIM_RATE, q=padded(q, q[0], q[-1]),
                 qd=padded(f[QD_COLUMNS].to_numpy(), zero, zero),
                 effort=padded(effort, effort[0], effort[-1]),
                 wrench=padded(f[WRENCH_COLUMNS].to_numpy(), _static_wrench(q[0], phi),
                               _static_wrench(q[-1], phi)),
                 phi_payload=md.phi_payload, raw=ds)


@pytest.fixture(scope="module")
def truth(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Truth]:
    root = tmp_path_factory.mktemp("import_truth")
    out = {}
    for name, payload in (("calibration", "none"),
                          ("payload", "box:mass=1.2,size=0.1x0.1x0.1")):
        path = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=21,
                                          payload=payload, excitation_duration=10.0,
                                          rate_hz=SIM_RATE), path, progress=False)
        out[name] = _truth(read_dataset(path))
    return out


def _errors(imported: Path | Dataset, calibration: Path | Dataset, truth: Truth
            ) -> dict[str, float]:
    ident = identify_payload(imported, calibration=calibration, robot=URDF)
    assert truth.phi_payload is not None
    return parameter_errors(ident.parameters,
                            InertialParameters(torch.tensor(truth.phi_payload)))


def _assert_targets(err: dict[str, float]) -> None:
    for key, bound in TARGETS.items():
        assert err[key] < bound, f"{key} = {err[key]:.4g} >= {bound} ({err})"


# --------------------------------------------------------------------------- writers


def write_rtde(path: Path, tr: Truth, *, sep: str = " ", wrench: str = "external",
               tcp_hook_inverse: object = None) -> Path:
    """An RTDE client log: controller time, actual_q/qd, actual_current; the wrench of an
    external sensor in the same file (at the joint-state rate) or none."""
    j = tr.joints()
    cols: dict[str, np.ndarray] = {"timestamp": T0 + tr.t[j]}
    for i in range(6):
        cols[f"actual_q_{i}"] = tr.q[j, i]
    for i in range(6):
        cols[f"actual_qd_{i}"] = tr.qd[j, i]
    for i in range(6):
        cols[f"actual_current_{i}"] = tr.effort[j, i] / TORQUE_K[i]
    for i in range(6):
        cols[f"target_moment_{i}"] = tr.effort[j, i] * 1.01
    if wrench == "external":
        for k, name in enumerate(("ft_fx", "ft_fy", "ft_fz", "ft_tx", "ft_ty", "ft_tz")):
            cols[name] = tr.wrench[j, k]
    elif wrench == "tcp":
        assert callable(tcp_hook_inverse)
        w = tcp_hook_inverse(tr.q[j], tr.wrench[j])
        for i in range(6):
            cols[f"actual_TCP_force_{i}"] = w[:, i]
    pd.DataFrame(cols).to_csv(path, sep=sep, index=False)
    return path


def write_ros(joint_path: Path, wrench_path: Path, tr: Truth, *, sign: float = -1.0,
              wrench_clock_offset: float = 0.0, drop: str | None = None) -> tuple[Path, Path]:
    """JointState in long form (alphabetical joints + a gripper finger), WrenchStamped with
    header.stamp.sec/nanosec at 250 Hz and the body-on-sensor sign."""
    j = tr.joints()
    t = EPOCH + tr.t[j]
    urdf_names = list(urdf_joint_names(URDF))
    rows = []
    for k in range(len(t)):
        for name in ROS_ORDER:
            if name == drop:
                continue
            if name == "finger_joint":
                rows.append((t[k], name, 0.4, np.nan, np.nan))  # empty cells
                continue
            i = urdf_names.index(name)
            rows.append((t[k], name, tr.q[j][k, i], tr.qd[j][k, i], tr.effort[j][k, i]))
    pd.DataFrame(rows, columns=["time", "name", "position", "velocity", "effort"]).to_csv(
        joint_path, index=False)
    w = tr.wrenches()
    tw = tr.t[w] + wrench_clock_offset
    sec = np.floor(tw).astype(np.int64)
    nsec = np.round((tw - sec) * 1e9).astype(np.int64)
    frame = pd.DataFrame({"header.stamp.sec": sec + int(EPOCH),
                          "header.stamp.nanosec": nsec})
    for k, name in enumerate(("wrench.force.x", "wrench.force.y", "wrench.force.z",
                              "wrench.torque.x", "wrench.torque.y", "wrench.torque.z")):
        frame[name] = sign * tr.wrench[w, k]
    frame.to_csv(wrench_path, index=False)
    return joint_path, wrench_path


def write_wide(path: Path, tr: Truth) -> Path:
    """A plain logger: time in ms, angles in degrees, wrench in the same rows."""
    j = tr.joints()
    cols: dict[str, np.ndarray] = {"time_ms": 1000.0 * tr.t[j]}
    for i in range(6):
        cols[f"pos{i + 1}"] = np.degrees(tr.q[j, i])
        cols[f"vel{i + 1}"] = np.degrees(tr.qd[j, i])
        cols[f"tau{i + 1}"] = tr.effort[j, i]
    for k, axis in enumerate(("Fx", "Fy", "Fz", "Mx", "My", "Mz")):
        cols[axis] = tr.wrench[j, k]
    pd.DataFrame(cols).to_csv(path, index=False)
    return path


WIDE_TEXT = ("t=time_ms,q=pos{j},qd=vel{j},effort=tau{j},wrench=Fx:Fy:Fz:Mx:My:Mz,"
             "time_unit=ms,angle_unit=deg")


# --------------------------------------------------------------------------- recovery


def _import_rtde(path: Path) -> Dataset:
    joints, wrench = read_rtde_csv(path, torque_constants=TORQUE_K)
    return build_dataset(joints, wrench, robot=URDF, source_format="rtde").dataset


def test_rtde_log_recovers_the_payload(truth: dict[str, Truth], tmp_path: Path) -> None:
    ds = {name: _import_rtde(write_rtde(tmp_path / f"{name}.csv", tr))
          for name, tr in truth.items()}
    md = ds["payload"].metadata
    assert md.kind == "imported" and md.seed is None
    assert md.robot_hash == robot_hash(URDF.read_text())
    assert md.sample_rate_hz == pytest.approx(125.0)
    assert md.extra["source_format"] == "rtde" and md.extra["wrench_sign"] == 1
    assert "torque constants" in md.extra["effort_source"]
    assert "differentiate(signal.lowpass(qd" in md.extra["derived"]["qdd"]
    assert ds["payload"].trajectory_ids() == [0]
    # efforts are currents times the torque constants: back to the simulator's values
    np.testing.assert_allclose(ds["payload"].frame[EFFORT_COLUMNS].to_numpy(),
                               _kept(truth["payload"], ds["payload"]).effort, rtol=1e-12,
                               atol=1e-12)
    _assert_targets(_errors(ds["payload"], ds["calibration"], truth["payload"]))


def test_rtde_import_without_rests_is_lossless(truth: dict[str, Truth], tmp_path: Path
                                               ) -> None:
    """Without spliced rests the import gives back the simulator's own 125 Hz rows, and
    identification the very same answer as on the simulator's file.

    The same answer needs the same inputs: q, qd, efforts and wrench are, but qdd is derived
    on import (the simulator's file has its exact qdd), so the comparison uses the
    preprocessing that re-derives qdd from qd (``filtering="signals"``); the default
    (parallel filtering, which uses the recorded qdd) is checked to agree closely."""
    ds, direct = {}, {}
    for name, tr in truth.items():
        assert tr.raw is not None
        ds[name] = _import_rtde(write_rtde(tmp_path / f"{name}.csv", _truth(tr.raw, 0.0)))
        rows = tr.raw.frame.iloc[::JOINT_STEP].reset_index(drop=True)
        direct[name] = Dataset(rows, dataclasses.replace(tr.raw.metadata,
                                                         sample_rate_hz=SIM_RATE / JOINT_STEP))
        cols = [*Q_COLUMNS, *QD_COLUMNS, *EFFORT_COLUMNS, *WRENCH_COLUMNS]
        assert len(ds[name].frame) == len(rows)
        # efforts went through currents (/ K, * K): float rounding only
        np.testing.assert_allclose(ds[name].frame[cols].to_numpy(), rows[cols].to_numpy(),
                                   rtol=1e-13, atol=1e-13)
    for source in ("wrench", "effort"):
        # (the import read currents with given constants: the gains' uncertainty would
        # refuse the effort route; the estimates are what is compared here)
        # (one effort model for both: by default currents take the calibrated one)
        got = identify_payload(ds["payload"], calibration=ds["calibration"], robot=URDF,
                               source=source, filtering="signals", allow_uncertain_gains=True,
                               effort_model="urdf")
        want = identify_payload(direct["payload"], calibration=direct["calibration"],
                                robot=URDF, source=source, filtering="signals",
                                effort_model="urdf")
        torch.testing.assert_close(got.parameters.phi, want.parameters.phi, rtol=1e-8,
                                   atol=1e-10)
    got = identify_payload(ds["payload"], calibration=ds["calibration"], robot=URDF)
    want = identify_payload(direct["payload"], calibration=direct["calibration"], robot=URDF)
    assert abs(float(got.parameters.mass - want.parameters.mass)) < 1e-3 * float(
        want.parameters.mass)
    assert float(torch.linalg.vector_norm(got.parameters.com - want.parameters.com)) < 1e-4


def _kept(tr: Truth, ds: Dataset) -> Truth:
    """The truth at the imported samples (the joint-state instants that were kept)."""
    seg = ds.metadata.extra["segments_source_clock"][0]
    j = tr.joints()
    t_src = T0 + tr.t[j]
    keep = (t_src >= seg[1] - 1e-9) & (t_src <= seg[2] + 1e-9)
    return Truth(t=tr.t[j][keep], q=tr.q[j][keep], qd=tr.qd[j][keep],
                 effort=tr.effort[j][keep], wrench=tr.wrench[j][keep],
                 phi_payload=tr.phi_payload)


def test_rests_are_trimmed_to_keep_rest(truth: dict[str, Truth], tmp_path: Path) -> None:
    """1.5 s of stillness on each side is cut to keep_rest_s = 0.5 s (62 samples) counted
    from where the filtered |qd| first exceeds the threshold: a few of the kept samples are
    the motion's first (and last) milliseconds, the rest are the padded stillness."""
    ds = _import_rtde(write_rtde(tmp_path / "p.csv", truth["payload"]))
    still = ~ds.frame[QD_COLUMNS].to_numpy().any(axis=1)  # the padded rows have qd == 0
    lead = int(np.argmin(still))
    trail = int(np.argmin(still[::-1]))
    keep = round(0.5 * 125)
    assert keep - 10 <= lead <= keep and keep - 10 <= trail <= keep, (lead, trail)


def test_ros_recording_at_two_rates_with_clock_offset_recovers(truth: dict[str, Truth],
                                                               tmp_path: Path) -> None:
    """Joint states at 125 Hz (alphabetical, with a gripper finger), the wrench at 250 Hz
    on other instants, of the opposite sign and on a clock 0.25 s ahead."""
    ds = {}
    for name, tr in truth.items():
        jp, wp = write_ros(tmp_path / f"{name}_js.csv", tmp_path / f"{name}_w.csv", tr,
                           wrench_clock_offset=0.25)
        joints = read_ros_joint_states_csv(jp)
        wrench = read_wrench_csv(wp)
        opts = ImportOptions(wrench_sign=-1, wrench_time_offset_s=-0.25)
        ds[name] = build_dataset(joints, wrench, robot=URDF, options=opts,
                                 source_format="ros").dataset
    md = ds["payload"].metadata
    assert md.extra["dropped_joints"] == ["finger_joint"]
    assert md.extra["joint_names"] == list(urdf_joint_names(URDF))
    assert md.extra["wrench_sign"] == -1
    assert md.extra["source_wrench_convention"] == "body_on_sensor"
    assert md.wrench_convention == "sensor_on_body"
    # joints back in URDF order: q equals the truth's at the kept instants
    t_kept = np.array(md.extra["segments_source_clock"][0][1:3]) - EPOCH
    j = truth["payload"].joints()
    keep = (truth["payload"].t[j] >= t_kept[0] - 1e-6) & (truth["payload"].t[j] <= t_kept[1] + 1e-6)
    np.testing.assert_allclose(ds["payload"].frame[Q_COLUMNS].to_numpy(),
                               truth["payload"].q[j][keep], rtol=0, atol=1e-12)
    # The wrench, interpolated midway between samples h = 4 ms apart, is off by at most the
    # linear-interpolation bound h^2/8 max|f''| (f'' from the 500 Hz truth; the joints'
    # Coulomb friction jerks the arm at velocity reversals, so max|f''| is ~1e5 N/s^2 and
    # the bound ~0.3 N there), and by far less elsewhere (median below 1 mN). The splices
    # of rest and motion, where the test's ground truth itself jumps, are left out.
    tr = truth["payload"]
    motion = (tr.t[j][keep] > REST_S + 0.01) & (tr.t[j][keep] < tr.t[-1] - REST_S - 0.01)
    err = np.abs(ds["payload"].frame[WRENCH_COLUMNS].to_numpy() - tr.wrench[j][keep])[motion]
    inner = slice(round(REST_S * SIM_RATE) + 5, -round(REST_S * SIM_RATE) - 5)
    d2 = np.abs(np.diff(tr.wrench[inner], 2, axis=0)).max(axis=0) * SIM_RATE**2
    h = WRENCH_STEP / SIM_RATE
    assert np.all(err.max(axis=0) <= 1.01 * h**2 / 8 * d2 + 1e-9), (err.max(0), h**2 / 8 * d2)
    assert np.median(err[:, :3]) < 1e-3 and np.median(err[:, 3:]) < 1e-4
    _assert_targets(_errors(ds["payload"], ds["calibration"], truth["payload"]))
    assert wrench_sign_check(ds["payload"], URDF) is None


def test_wide_csv_with_text_and_yaml_mapping(truth: dict[str, Truth], tmp_path: Path) -> None:
    yaml_path = tmp_path / "columns.yaml"
    yaml_path.write_text("t: time_ms\nq: pos{j}\nqd: vel{j}\neffort: tau{j}\n"
                         "wrench: [Fx, Fy, Fz, Mx, My, Mz]\ntime_unit: ms\nangle_unit: deg\n")
    assert ColumnMapping.load(yaml_path) == ColumnMapping.parse(WIDE_TEXT)
    ds = {}
    for name, tr in truth.items():
        joints, wrench = read_wide_csv(write_wide(tmp_path / f"{name}.csv", tr), yaml_path)
        ds[name] = build_dataset(joints, wrench, robot=URDF, source_format="wide").dataset
    _assert_targets(_errors(ds["payload"], ds["calibration"], truth["payload"]))


def test_continuous_recording_is_split_at_rests(truth: dict[str, Truth], tmp_path: Path
                                                ) -> None:
    """Motion, 2 s of rest, the same motion backwards, rest. (A rigid body's wrench is
    unchanged by reversing time: w -> -w and the rest of Newton–Euler is even in w.)"""
    tr = truth["payload"]
    back = Truth(t=tr.t, q=tr.q[::-1], qd=-tr.qd[::-1], effort=tr.effort[::-1],
                 wrench=tr.wrench[::-1], phi_payload=tr.phi_payload)
    n = len(tr.t)
    both = Truth(t=np.arange(2 * n) / SIM_RATE, q=np.vstack((tr.q, back.q)),
                 qd=np.vstack((tr.qd, back.qd)), effort=np.vstack((tr.effort, back.effort)),
                 wrench=np.vstack((tr.wrench, back.wrench)), phi_payload=tr.phi_payload)
    ds = _import_rtde(write_rtde(tmp_path / "both.csv", both))
    assert ds.trajectory_ids() == [0, 1]
    lengths = [len(rows) for _, rows in ds.trajectories()]
    assert abs(lengths[0] - lengths[1]) <= 2
    cal = _import_rtde(write_rtde(tmp_path / "cal.csv", truth["calibration"]))
    _assert_targets(_errors(ds, cal, tr))


def test_actual_tcp_force_through_the_urdf_transform(truth: dict[str, Truth],
                                                     tmp_path: Path) -> None:
    """RTDE actual_TCP_force (base axes, about the TCP) is refused without a transform and
    mapped back exactly into the measurement frame with the CLI's URDF-based one."""
    kin_mf, kin_tcp = KIN, SensorKinematics(URDF, sensor_frame="tcp")

    def to_base_tcp(q: np.ndarray, w: np.ndarray) -> np.ndarray:
        R, p_mf = (x.numpy() for x in kin_mf.pose(torch.as_tensor(q)))
        _, p_tcp = (x.numpy() for x in kin_tcp.pose(torch.as_tensor(q)))
        f_b = np.einsum("nij,nj->ni", R, w[:, :3])
        tau_b = np.einsum("nij,nj->ni", R, w[:, 3:]) - np.cross(p_tcp - p_mf, f_b)
        return np.hstack((f_b, tau_b))

    path = write_rtde(tmp_path / "tcp.csv", truth["payload"], wrench="tcp",
                      tcp_hook_inverse=to_base_tcp)
    joints, wrench = read_rtde_csv(path, torque_constants=TORQUE_K)
    assert wrench is not None and wrench.frame == "base_tcp"
    with pytest.raises(DatasetError, match=r"actual_TCP_force: base axes.*refused"):
        build_dataset(joints, wrench, robot=URDF)
    hook = tcp_wrench_to_sensor(URDF, "base", "ft_frame", "tcp")
    ds = build_dataset(joints, wrench, robot=URDF,
                       options=ImportOptions(wrench_to_sensor=hook)).dataset
    kept = _kept(truth["payload"], ds)
    np.testing.assert_allclose(ds.frame[WRENCH_COLUMNS].to_numpy(), kept.wrench, rtol=0,
                               atol=1e-9)


# --------------------------------------------------------------------------- CLI


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="torch-payload")
    add_import_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


def test_cli_imports_and_identify_recovers(truth: dict[str, Truth], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = {}
    for name, tr in truth.items():
        jp, wp = write_ros(tmp_path / f"{name}_js.csv", tmp_path / f"{name}_w.csv", tr)
        out[name] = tmp_path / "data" / f"{name}.parquet"
        status = _cli(["import", "--format", "ros", "--input", str(jp), "--wrench", str(wp),
                       "--wrench-sign", "-1", "--robot", str(URDF), "--out", str(out[name])])
        assert status == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "1 trajectories" in text and "warning" not in text
    assert run_import is not None and out["payload"].is_file()
    _assert_targets(_errors(out["payload"], out["calibration"], truth["payload"]))


def test_cli_warns_about_a_flipped_sensor_and_refuses_cleanly(
        truth: dict[str, Truth], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    jp, wp = write_ros(tmp_path / "js.csv", tmp_path / "w.csv", truth["payload"])
    status = _cli(["import", "--format", "ros", "--input", str(jp), "--wrench", str(wp),
                   "--out", str(tmp_path / "p.parquet")])  # forgot --wrench-sign -1
    assert status == 0
    assert "warning: the force follows gravity" in capsys.readouterr().out
    jp, wp = write_ros(tmp_path / "js2.csv", tmp_path / "w2.csv", truth["payload"],
                       drop="wrist_2_joint")
    status = _cli(["import", "--format", "ros", "--input", str(jp), "--wrench", str(wp),
                   "--out", str(tmp_path / "q.parquet")])
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith("torch-payload import: error:") and "wrist_2_joint" in err
    assert not (tmp_path / "q.parquet").exists()


# --------------------------------------------------------------------------- refusals


@pytest.fixture(scope="module")
def rtde_file(truth: dict[str, Truth], tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_rtde(tmp_path_factory.mktemp("rtde") / "log.csv", truth["payload"])


def _edit(src: Path, dst: Path, fn: object) -> Path:
    frame = pd.read_csv(src, sep=r"\s+", engine="python")
    assert callable(fn)
    fn(frame)
    frame.to_csv(dst, sep=" ", index=False)
    return dst


def test_streams_that_do_not_overlap_are_refused(truth: dict[str, Truth], tmp_path: Path
                                                 ) -> None:
    jp, wp = write_ros(tmp_path / "js.csv", tmp_path / "w.csv", truth["payload"],
                       wrench_clock_offset=1000.0)
    with pytest.raises(DatasetError, match=r"do not overlap in time.*refused"):
        build_dataset(read_ros_joint_states_csv(jp), read_wrench_csv(wp), robot=URDF)


def test_partial_overlap_is_cut_and_reported(truth: dict[str, Truth], tmp_path: Path) -> None:
    jp, wp = write_ros(tmp_path / "js.csv", tmp_path / "w.csv", truth["payload"],
                       wrench_clock_offset=1.0)  # the wrench starts and ends 1 s late
    res = build_dataset(read_ros_joint_states_csv(jp), read_wrench_csv(wp), robot=URDF,
                        options=ImportOptions(wrench_sign=-1))
    assert any(r.startswith("repaired: cut") and "outside the wrench" in r
               for r in res.report.repairs)


def test_a_missing_joint_is_named(truth: dict[str, Truth], tmp_path: Path) -> None:
    jp, wp = write_ros(tmp_path / "js.csv", tmp_path / "w.csv", truth["payload"],
                       drop="wrist_3_joint")
    with pytest.raises(DatasetError, match=r"missing joint\(s\) \['wrist_3_joint'\].*refused"):
        build_dataset(read_ros_joint_states_csv(jp), read_wrench_csv(wp), robot=URDF)


def test_a_backwards_clock_is_refused_naming_the_line(rtde_file: Path, tmp_path: Path) -> None:
    def swap(frame: pd.DataFrame) -> None:
        frame.loc[[100, 101], "timestamp"] = frame.loc[[101, 100], "timestamp"].to_numpy()

    bad = _edit(rtde_file, tmp_path / "back.csv", swap)
    # data row 101 (0-based) is line 103: the header is line 1
    with pytest.raises(DatasetError, match=r"clock runs backwards at line 103.*refused"):
        read_rtde_csv(bad, torque_constants=TORQUE_K)


def test_an_unknown_column_layout_lists_found_and_expected(rtde_file: Path, tmp_path: Path
                                                            ) -> None:
    def rename(frame: pd.DataFrame) -> None:
        frame.columns = [c.replace("actual_q_", "joint") for c in frame.columns]

    bad = _edit(rtde_file, tmp_path / "renamed.csv", rename)
    with pytest.raises(DatasetError, match=r"unknown column layout; found columns "
                                           r"\['timestamp', 'joint0'.*expected RTDE fields"):
        read_rtde_csv(bad, torque_constants=TORQUE_K)
    wide = tmp_path / "w.csv"
    pd.DataFrame({"a": [0.0, 1.0], "b": [1.0, 2.0]}).to_csv(wide, index=False)
    with pytest.raises(DatasetError, match=r"unknown column layout.*\['a', 'b'\].*time column"):
        read_wrench_csv(wide)
    with pytest.raises(DatasetError, match=r"unknown column layout.*missing"):
        read_wide_csv(wide, WIDE_TEXT)


def test_gaps_split_by_default_or_are_refused(rtde_file: Path, tmp_path: Path) -> None:
    frame = pd.read_csv(rtde_file, sep=r"\s+", engine="python")
    gappy = tmp_path / "gap.csv"
    # 0.512 s (64 samples) out of the middle of the motion
    frame.drop(index=range(600, 663)).to_csv(gappy, sep=" ", index=False)
    joints, wrench = read_rtde_csv(gappy, torque_constants=TORQUE_K)
    res = build_dataset(joints, wrench, robot=URDF)
    assert res.dataset.trajectory_ids() == [0, 1]
    assert any("repaired: split the recording at a gap of 0.512 s" in r
               for r in res.report.repairs)
    with pytest.raises(DatasetError, match=r"gap of 0.512 s.*at line 602.*refused"):
        build_dataset(joints, wrench, robot=URDF, options=ImportOptions(on_gap="refuse"))


def test_currents_without_torque_constants_are_refused(rtde_file: Path) -> None:
    with pytest.raises(DatasetError, match=r"publishes none.*refused.*--torque-constants"):
        read_rtde_csv(rtde_file)
    joints, _ = read_rtde_csv(rtde_file, effort="target_moment")
    assert "model torque" in joints.effort_source and joints.notes


def test_comma_separated_rtde_and_repeated_rows(truth: dict[str, Truth], tmp_path: Path
                                                ) -> None:
    path = write_rtde(tmp_path / "comma.csv", truth["calibration"], sep=",")
    frame = pd.read_csv(path)
    frame = pd.concat([frame.iloc[:50], frame.iloc[49:50], frame.iloc[50:]])  # a repeat
    frame.to_csv(path, index=False)
    joints, wrench = read_rtde_csv(path, torque_constants=TORQUE_K)
    assert len(joints.t) == len(frame) - 1 and wrench is not None
    frame.iloc[50, frame.columns.get_loc("actual_q_0")] += 0.1  # same time, other values
    frame.to_csv(path, index=False)
    with pytest.raises(DatasetError, match=r"same time .* different values.*refused"):
        read_rtde_csv(path, torque_constants=TORQUE_K)


def test_missing_wrench_and_effort_need_consent(rtde_file: Path) -> None:
    joints, _ = read_rtde_csv(rtde_file, effort="none")
    with pytest.raises(DatasetError, match=r"no joint efforts.*refused"):
        build_dataset(joints, None, robot=URDF, options=ImportOptions(allow_missing_wrench=True))
    joints, _ = read_rtde_csv(rtde_file, torque_constants=TORQUE_K)
    with pytest.raises(DatasetError, match=r"no wrench stream.*refused"):
        build_dataset(joints, None, robot=URDF)
    ds = build_dataset(joints, None, robot=URDF,
                       options=ImportOptions(allow_missing_wrench=True)).dataset
    assert ds.metadata.extra["wrench_source"] == "none (zeros)"
    assert not ds.frame[WRENCH_COLUMNS].to_numpy().any()


def test_write_is_atomic_and_round_trips(rtde_file: Path, tmp_path: Path) -> None:
    joints, wrench = read_rtde_csv(rtde_file, torque_constants=TORQUE_K)
    res = build_dataset(joints, wrench, robot=URDF)
    report = write_import(res, tmp_path / "sub" / "x.parquet")
    assert report.path == tmp_path / "sub" / "x.parquet"
    back = read_dataset(report.path)
    pd.testing.assert_frame_equal(back.frame, res.dataset.frame)
    assert back.metadata == res.dataset.metadata
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["x.parquet"]  # no temp left


def test_options_and_mappings_are_checked() -> None:
    with pytest.raises(DatasetError, match="wrench_sign: expected"):
        ImportOptions(wrench_sign=2)
    with pytest.raises(DatasetError, match="unknown key"):
        ColumnMapping.parse("t=a,q=b{i},speed=c{i}")
    with pytest.raises(DatasetError, match="needs joints"):
        ColumnMapping.parse("t=a,q=pos_{name}")
    m = ColumnMapping.parse("t=a,q=pos_{name},joints=j0:j1:j2:j3:j4:j5,effort_scale=2")
    assert m.q[3] == "pos_j3" and m.effort_scale == (2.0,) * 6
    assert urdf_joint_names(URDF)[0] == "shoulder_pan_joint"
    with pytest.raises(DatasetError, match="not a link"):
        urdf_joint_names(URDF, sensor_frame="nope")
