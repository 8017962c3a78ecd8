"""End-to-end identification from simulated recordings (the physics baseline).

Noise-free data: the simulator's own numbers (float64 MuJoCo) in, so the estimates must be
close to exact; the bounds are the identification issue's noise-free targets (mass 0.1 %,
centre of mass 0.5 mm, inertia 2 %), not looser ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import torch

from torch_payload.cli import main
from torch_payload.datasets import Dataset, read_dataset
from torch_payload.rigid_body.identification import IdentificationError
from torch_payload.sim import GenerationConfig, generate_dataset
from torch_payload.usecases.identify import identify_payload

PAYLOADS = {
    "box": "box:mass=1.2,size=0.1x0.1x0.1",
    "cylinder": "cylinder:mass=2.0,radius=0.05,length=0.2,offset=0.02,-0.01,0.03",
}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("ident")
    out = {}
    for name, spec in {"calibration": "none", **PAYLOADS}.items():
        out[name] = root / f"{name}.parquet"
        generate_dataset(GenerationConfig(dataset="excitation", trajectories=1, seed=21,
                                          payload=spec, excitation_duration=10.0),
                         out[name], progress=False)
    return out


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
@pytest.mark.parametrize("method", ["ols", "tls", "consistent"])
def test_noise_free_recovery_from_the_sensor(recordings: dict[str, Path], payload: str,
                                             method: str) -> None:
    ident = identify_payload(recordings[payload], calibration=recordings["calibration"],
                             method=method, cutoff_hz=None)
    err = ident.errors()
    assert err is not None and ident.body == "payload"
    assert err["mass_error_pct"] < 0.1
    assert err["com_error_mm"] < 0.5
    assert err["inertia_error_pct"] < 2.0
    assert ident.result.physically_consistent


def test_filtered_noise_free_data_still_meets_the_targets(recordings: dict[str, Path]) -> None:
    """The default 10 Hz low-pass leaves the smooth excitation's content alone."""
    err = identify_payload(recordings["box"], calibration=recordings["calibration"]).errors()
    assert err is not None
    assert err["mass_error_pct"] < 0.1 and err["com_error_mm"] < 0.5
    assert err["inertia_error_pct"] < 2.0


@pytest.mark.parametrize("cutoff_hz", [10.0, 3.0])
def test_parallel_filtering_is_exact_on_noise_free_data(recordings: dict[str, Path],
                                                        cutoff_hz: float) -> None:
    """Filtering the regressor's columns and the wrench alike keeps the exact linear
    equation exact at any cut-off; filtering the signals first does not (the filter does
    not commute with the regressor's nonlinearity), which is what made the small payloads'
    inertia miss the noise-free target before."""
    cal = recordings["calibration"]
    exact = identify_payload(recordings["box"], calibration=cal, cutoff_hz=cutoff_hz).errors()
    old = identify_payload(recordings["box"], calibration=cal, cutoff_hz=cutoff_hz,
                           filtering="signals").errors()
    assert exact is not None and old is not None
    assert exact["mass_error_pct"] < 1e-4 and exact["com_error_mm"] < 1e-4
    assert exact["inertia_error_pct"] < 1e-3
    assert old["inertia_error_pct"] > 100 * exact["inertia_error_pct"]


def test_unknown_filtering_is_refused(recordings: dict[str, Path]) -> None:
    with pytest.raises(ValueError, match="filtering: expected one of regressor, signals"):
        identify_payload(recordings["box"], filtering="wavelet")


def test_without_calibration_the_effective_body_is_identified(recordings: dict[str, Path]
                                                               ) -> None:
    gripper = identify_payload(recordings["calibration"], cutoff_hz=None)
    assert gripper.body == "effective" and gripper.truth is None  # no payload in the file
    md = read_dataset(recordings["calibration"]).metadata
    assert md.phi_gripper is not None
    torch.testing.assert_close(gripper.parameters.phi,
                               torch.tensor(md.phi_gripper, dtype=torch.float64),
                               rtol=0, atol=2e-5)
    both = identify_payload(recordings["box"], cutoff_hz=None)
    assert both.body == "effective"
    err = both.errors()
    assert err is not None and err["mass_error_pct"] < 0.1


def test_effort_route_noise_free(recordings: dict[str, Path]) -> None:
    """Efforts alone: friction and MuJoCo's soft Coulomb constraint are not in the nominal
    model, so it is less exact than the sensor; the targets are those of `realistic`."""
    ident = identify_payload(recordings["cylinder"], calibration=recordings["calibration"],
                             source="effort", cutoff_hz=None)
    err = ident.errors()
    assert err is not None and ident.source == "effort"
    assert err["mass_error_pct"] < 3.0 and err["com_error_mm"] < 10.0
    assert any("robot model" in n and "smoothing with the smallest residual" in n
               for n in ident.notes)


def test_effort_route_needs_a_calibration(recordings: dict[str, Path]) -> None:
    with pytest.raises(ValueError, match="--calibration: the effort source needs"):
        identify_payload(recordings["box"], source="effort")


def test_recording_of_another_robot_is_refused(recordings: dict[str, Path],
                                               tmp_path: Path) -> None:
    ds = read_dataset(recordings["box"])
    other = tmp_path / "other.urdf"
    other.write_text(Path(ds.metadata.extra["robot_source"]).read_text() + "\n<!-- edited -->")
    with pytest.raises(ValueError, match="another robot description"):
        identify_payload(recordings["box"], robot=other)


def test_a_robot_at_rest_is_refused(recordings: dict[str, Path], tmp_path: Path) -> None:
    ds = read_dataset(recordings["box"])
    frame = ds.frame.copy()
    first = frame.iloc[0]
    for col in frame.columns:
        if col not in ("trajectory_id", "t"):
            frame[col] = first[col]
    for col in [c for c in frame.columns if c.startswith(("qd_", "qdd_"))]:
        frame[col] = 0.0
    still = Dataset(frame, ds.metadata)
    with pytest.raises(IdentificationError, match="rank"):
        identify_payload(still, cutoff_hz=None)


def test_too_short_to_filter(recordings: dict[str, Path]) -> None:
    ds = read_dataset(recordings["box"])
    short = Dataset(ds.frame.iloc[:10].reset_index(drop=True), ds.metadata)
    with pytest.raises(ValueError, match="trajectory 0 has 10 samples"):
        identify_payload(short)


def test_cli_json_and_table(recordings: dict[str, Path],
                            capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["identify", "--data", str(recordings["box"]), "--calibration",
                 str(recordings["calibration"]), "--method", "consistent", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("phi", "mass_kg", "com_m", "inertia_com_kgm2", "std", "condition_number",
                "physically_consistent", "source", "method"):
        assert key in out
    assert len(out["phi"]) == 10 and len(out["com_m"]) == 3
    assert abs(out["mass_kg"] - 1.2) < 1e-3 and out["method"] == "consistent"
    assert out["errors"]["mass_error_pct"] < 0.1
    code = main(["identify", "--data", str(recordings["box"])])
    table = capsys.readouterr().out
    assert code == 0 and "errors vs ground truth" in table and "truth" in table
    code = main(["identify", "--data", str(recordings["box"]), "--calibration",
                 str(recordings["calibration"]), "--filtering", "signals", "--json"])
    old = json.loads(capsys.readouterr().out)
    assert code == 0 and old["errors"]["inertia_error_pct"] > out["errors"]["inertia_error_pct"]


def test_cli_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "--data", str(tmp_path / "missing.parquet")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "foreign.parquet"
    pd.DataFrame({"a": [1.0]}).to_parquet(bad)
    assert main(["identify", "--data", str(bad)]) == 2
    assert "foreign schema" in capsys.readouterr().err



def test_identifiable_columns_ignore_rounding_noise_columns() -> None:
    """A link column that is zero but for float64 rounding is not a parameter (scaled to unit
    norm it would look independent); a small but genuine one is kept."""
    from torch_payload.usecases.identify import _identifiable_columns

    g = torch.Generator().manual_seed(3)
    base = torch.randn(2000, 3, dtype=torch.float64, generator=g)
    real = torch.randn(2000, 3, dtype=torch.float64, generator=g)
    real[:, 2] *= 1e-4  # small, independent: kept
    noise = 1e-17 * torch.randn(2000, 1, dtype=torch.float64, generator=g)
    dependent = (base[:, :1] + real[:, :1])  # in the span: dropped
    A = torch.cat((base, real, noise, dependent), 1)
    assert _identifiable_columns(A, first=3) == [0, 1, 2]


def test_coulomb_choice_is_the_smallest_plain_fit_residual() -> None:
    """The effort route's choice of the Coulomb smoothing from one factorisation of all the
    candidates' columns (``identify._coulomb_choice``) gives each candidate the residual
    of its own plain fit (``_plain_fit`` on its full rows), so the same choice; here on
    random rows where each candidate is best once (the measurement made from it)."""
    from types import SimpleNamespace

    from torch_payload.usecases.identify import (
        _coulomb_choice,
        _plain_fit,
        _weighted_passes,
    )

    gen = torch.Generator().manual_seed(2)
    N, n_groups = 600, 2
    lengths = [350, 250]
    groups = [0, 1]
    P = 10 + 12 * n_groups + 7
    base = torch.randn(N, 6, P, generator=gen, dtype=torch.float64)
    cands = (0.0, 1e-3, 3e-3, 1e-2)
    frs = {vc: [torch.randn(n, 6, 12, generator=gen, dtype=torch.float64) for n in lengths]
           for vc in cands}

    def rows(vc: float) -> torch.Tensor:
        Y = base.clone()
        start = 0
        for fr, g in zip(frs[vc], groups, strict=True):
            for j in range(6):
                Y[start:start + len(fr), :, 10 + 12 * g + 2 * j + 1] = 0.0
                Y[start:start + len(fr), j, 10 + 12 * g + 2 * j + 1] = fr[:, j, 2 * j + 1]
            start += len(fr)
        return Y

    sig = SimpleNamespace(rate_hz=100.0, pending_cutoff_hz=None)
    x_true = torch.randn(P, generator=gen, dtype=torch.float64)
    for truth in cands:
        yy = rows(truth) @ x_true + 0.01 * torch.randn(N, 6, generator=gen,
                                                      dtype=torch.float64)
        rss = {}
        for vc in cands:
            for off in (0, 10):
                fit = _plain_fit(rows(vc)[..., off:], yy, ["u"] * (P - off), sig)  # type: ignore[arg-type]
                rss[vc, off] = float((fit.residual_rms ** 2).sum())
        for off, has_target in ((0, True), (10, False)):
            want = min(cands, key=lambda vc: rss[vc, off])
            got = _coulomb_choice((rows(cands[0]), yy, []), frs, groups, n_groups,
                                  has_target=has_target)
            assert got == want == truth
    # the passes on any rows with the same Gram matrix: the same fit
    R = torch.randn(6, 40, 9, generator=gen, dtype=torch.float64)
    Qm = torch.linalg.qr(torch.randn(6, 45, 45, generator=gen, dtype=torch.float64)).Q
    R2 = Qm[..., :40] @ R
    for a, b in zip(_weighted_passes(R, 40), _weighted_passes(R2, 40), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_effort_route_ripple_columns(recordings: dict[str, Path], tmp_path: Path,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """identify.RIPPLE: a torque ripple locked to the motor angle (the 6th harmonic of 101
    q, 2 N m on J2 and 1 N m on J3, the same unit in both recordings) added to the
    efforts is fitted as such by the ripple columns (its amplitude read back from them)
    and leaves the mass where it was without the ripple; off, the ripple lands in the rest
    of the fit. With a reference recording the ripple columns also enter the drive gains'
    calibration on the reference pair."""
    import math

    from torch_payload.datasets import EFFORT_COLUMNS, write_dataset
    from torch_payload.usecases import identify as identify_mod

    amp, phase = {1: 2.0, 2: 1.0}, {1: 0.4, 2: -1.1}
    paths = {}
    for name in ("calibration", "cylinder", "box"):
        ds = read_dataset(recordings[name])
        frame = ds.frame.copy()
        for j, a in amp.items():
            q = frame[f"q_{j + 1}"].to_numpy()
            frame[EFFORT_COLUMNS[j]] += a * pd.Series(
                [math.sin(6 * 101.0 * v + phase[j]) for v in q], index=frame.index)
        paths[name] = tmp_path / f"{name}_ripple.parquet"
        write_dataset(frame, ds.metadata, paths[name])

    def run(path: dict[str, Path], ripple: bool, **kw: object) -> tuple[float, dict[str, float]]:
        monkeypatch.setattr(identify_mod, "RIPPLE", ripple)
        ident = identify_payload(path["cylinder"], calibration=path["calibration"],
                                 source="effort", cutoff_hz=None, **kw)  # type: ignore[arg-type]
        err = ident.errors()
        assert err is not None
        assert any("torque ripple" in n for n in ident.notes) == ripple
        res = ident.result
        coef = dict(zip(res.extra_names, res.extra.tolist(), strict=True)) \
            if res.extra is not None else {}
        return err["mass_error_pct"], coef

    base, _ = run(recordings, False)
    off, off_coef = run(paths, False)
    on, coef = run(paths, True)
    assert not any(k.startswith("ripple_") for k in off_coef)
    for j, a in amp.items():
        got = math.hypot(coef[f"ripple_sin6_{j + 1}"], coef[f"ripple_cos6_{j + 1}"])
        assert got == pytest.approx(a, rel=0.05), (j, got)
        assert math.atan2(coef[f"ripple_cos6_{j + 1}"], coef[f"ripple_sin6_{j + 1}"]) \
            == pytest.approx(phase[j], abs=0.05)
    others = [abs(v) for k, v in coef.items() if k.startswith("ripple_")
              and not k.startswith(("ripple_sin6_2", "ripple_cos6_2", "ripple_sin6_3",
                                    "ripple_cos6_3"))]
    assert max(others) < 0.2  # the nominal simulation's own residual: up to 0.13 N m
    assert abs(on - base) < 0.25 * abs(off - base) + 0.05, (base, off, on)
    # with a reference (the box, 1.2 kg, the same motion as its robot-alone recording): the
    # two runs track the motion mrad apart, a radian of the 6th harmonic's phase, so the
    # ripple does not cancel in their difference and biases the drive gains unless their
    # calibration fits it too (6.2 % off without the columns, 0.1 % with them, measured)
    ref = {"reference_mass": 1.2}
    base, _ = run(recordings, False, reference=recordings["box"], **ref)
    off, _ = run(paths, False, reference=paths["box"], **ref)
    on, coef = run(paths, True, reference=paths["box"], **ref)
    assert abs(off - base) > 1.0
    assert abs(on - base) < 0.25 * abs(off - base), (base, off, on)
    for j, a in amp.items():
        got = math.hypot(coef[f"ripple_sin6_{j + 1}"], coef[f"ripple_cos6_{j + 1}"])
        assert got == pytest.approx(a, rel=0.05), (j, got)
