r"""Which dataset columns a model reads and predicts, and how they are standardized.

A :class:`FeatureSet` names the input columns ``x`` and the target columns ``y`` of a model,
by the column names of :mod:`torch_payload.datasets`. Two presets are the study's models:

- ``"effort"`` (GP_effort): ``x = (q, qd, qdd)`` (18) -> ``y = effort`` (6) [N m];
- ``"wrench"`` (GP_wrench): ``x = (q, qdd, effort)`` (18) -> ``y = (fx, fy, fz, tx, ty, tz)``
  (6) [N, N m], ``[force, torque]`` in the F/T measurement frame.

and one is not the study's:

- ``"wrench_qd"``: the study's wrench inputs followed by ``qd``, ``x = (q, qdd, effort,
  qd)`` (24) -> the wrench. The gripper's wrench depends on the MF's angular velocity
  (centripetal terms), which ``qd`` gives and ``(q, qdd, effort)`` does not; it is also
  what the ``"rigid_body"`` prior (:mod:`torch_payload.models.prior`) needs.

Any other set is a mapping ``{"inputs": [...], "targets": [...]}`` whose entries are column
names or the group names ``q``, ``qd``, ``qdd``, ``effort``, ``wrench`` (each expands to its
6 columns), e.g. ``{"inputs": ["q", "qd", "qdd", "effort"], "targets": ["wrench"]}``.

Columns are ordered group by group (all of ``q``, then all of ``qd`` ...), not interleaved
per joint as the study's eq. (21) writes them: with one ARD length-scale per input the
order does not change the model.

:class:`Standardizer` maps a column to zero mean and unit standard deviation with statistics
fitted on training rows only; it is an ``nn.Module`` whose statistics are buffers, so that
they travel in every ``state_dict`` and checkpoint.

:class:`InputPreprocessing` says how the *values* of the input columns are built from a
recording, one function for training (:meth:`InputPreprocessing.apply`, a whole frame) and
live (:meth:`InputPreprocessing.stream`, sample by sample), tested equal. ``"recorded"``
takes the file's columns as they are; there ``qdd`` is a logger's central difference of the
(noisy) ``qd``, which needs the *next* sample, so in a live loop it is not causal.
``"causal"`` rebuilds ``qdd`` from what the sample's time has: the backward difference of
``qd``, low-passed causally (the Butterworth of :mod:`torch_payload.signal`, started from
zero at each trajectory's start, as the online estimator's row filter is):

.. math::

    \ddot q_k = \mathrm{LP}\big((\dot q_k - \dot q_{k-1})\, f_s\big), \qquad
    \ddot q_0 = \mathrm{LP}(0)

q and qd stay as recorded (encoder quantisation and 3e-3 rad/s: small against their range),
unless ``velocity="from_q"``: then qd is rebuilt too, as the backward difference of q
(:math:`\dot q_k = (q_k - q_{k-1}) f_s`, 0 at a trajectory's first sample), and qdd is the
backward difference of *that* qd. A joint's encoder is the arm's finest sensor (an 18-bit
step, 2.4e-5 rad), so its difference over one 8 ms period (about 1.2e-3 rad/s of noise)
can be less noisy than a logged velocity estimate (the simulator's ``realistic`` 3e-3 rad/s
white; the difference's noise is at high frequencies, which the low-pass removes): on
the simulator's realistic noise, parallel-filtered at 10 Hz, qd's noise (against the
noise-free twin built the same way) falls from 1.2e-3 to 1.1e-4 rad/s and qdd's from
0.048 to 0.0064 rad/s^2, and on ``benchmarks/live.py``'s nominal unit the calibrated
physics' effort error on J1-3 (one-off, fitted on 5,000 training rows) from 1.42 / 1.12
/ 0.63 to 0.27 / 0.48 / 0.49 N m: the Coulomb term's sign near a velocity reversal is
what the noisy qd cost. The difference lags the instant by half a period (4 ms at
125 Hz), in training and live alike.

``"parallel"`` carries the identification's parallel filtering (``identify --filtering
regressor``, the online estimator's row filter: one filter on both sides of the equation)
over to a learned model, on the signals themselves: qdd rebuilt
causally as for ``"causal"`` but *not* low-passed on its own, then one causal Butterworth
:math:`\mathrm{LP}` (the same filter, restarted at each trajectory's start) applied to
*every* signal column, inputs and targets alike (q, qd, qdd, effort, wrench):

.. math::

    \tilde x_k = \mathrm{LP}(x)_k, \quad x \in \{q, \dot q, \Delta\dot q\, f_s, \tau, w\},
    \qquad \text{the model learns}\ \tilde\tau \approx f(\tilde q, \tilde{\dot q},
    \tilde{\ddot q})

The filter starts at rest on each trajectory's first sample (``start="rest"``: the samples
before it are taken as equal to it, which a trajectory that starts at rest makes true; the
backward difference is 0 there, so qdd starts from zero). Why it helps: the recorded qdd
is a difference of a noisy qd, and :math:`M(q)\,\ddot q` carries that differentiated
noise into the relation the model has to learn; ``"causal"`` filters qdd alone, which
leaves it ~42 ms (the filter's group delay) behind the effort it is paired with. Filtering
both sides keeps them in step. What commutes with the linear, time-invariant filter:

- exactly: the differentiation (:math:`\mathrm{LP}(\Delta\dot q) = \Delta\,\mathrm{LP}
  (\dot q)`, zero-state on the same samples), every term linear with constant coefficients
  (rotor inertia :math:`I_r\ddot q`, viscous :math:`f_v\dot q`, constant offsets: DC gain
  1), and the sensor noise, which stays additive (:math:`\mathrm{LP}(\tau+\epsilon) =
  \mathrm{LP}(\tau)+\mathrm{LP}(\epsilon)`);
- only approximately: the terms nonlinear in the state, :math:`M(q)\ddot q`, :math:`g(q)`,
  :math:`C(q,\dot q)\dot q`, :math:`\mathrm{LP}(M(q)\ddot q) \approx M(\mathrm{LP}\,q)\,
  \mathrm{LP}(\ddot q)`, with an error of the order of :math:`\dot M` times the filter's
  time constant (the arm's configuration must change slowly against the filter's ~40 ms
  group delay); and Coulomb friction, :math:`\mathrm{LP}(\mathrm{sign}\,\dot q) \ne
  \mathrm{sign}(\mathrm{LP}\,\dot q)`, which breaks for a few time constants at each
  velocity reversal (the identification's parallel filtering avoids this by filtering the
  rows built from the recorded signals instead; a GP's input is the signal itself). The GP
  learns what is left; on ``benchmarks/live.py``'s realistic rows the model's own error,
  not the filtered noise, is most of its remaining error (``benchmarks/README.md``).

The model's effort "noise" is then the *filtered* noise, :math:`\sigma\sqrt{\sum_k h_k^2}`
(:math:`h` the filter's impulse response; :meth:`InputPreprocessing.noise_gain`, about
0.40 at 10 Hz, 125 Hz), the floor a perfect model of the filtered noise-free effort would
score; its prediction is the *filtered* effort (and wrench), so whatever is measured minus
predicted must subtract it from the same filtered measurement (``live`` and ``replay``
take the measured values from the same stream).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import torch
from torch import nn

from torch_payload._validation import check_shape
from torch_payload.datasets import (
    COLUMN_UNITS,
    EFFORT_COLUMNS,
    Q_COLUMNS,
    QD_COLUMNS,
    QDD_COLUMNS,
    SENSOR_COLUMNS,
    WRENCH_COLUMNS,
)
from torch_payload.models._settings import INPUT_STD_FLOOR, TARGET_STD_FLOOR
from torch_payload.signal import (
    DEFAULT_CUTOFF_HZ,
    DEFAULT_ORDER,
    StreamingLowpass,
    causal_lowpass,
    filter_variance_inflation,
)

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "COLUMN_GROUPS",
    "INPUT_PREPROCESSINGS",
    "INPUT_VELOCITIES",
    "PRESETS",
    "CausalInputs",
    "FeatureSet",
    "FeatureSpec",
    "InputPreprocessing",
    "Standardizer",
    "input_std_floor",
    "resolve_features",
]

#: Group names accepted in feature lists, each standing for its 6 columns.
COLUMN_GROUPS: Final[Mapping[str, tuple[str, ...]]] = {
    "q": tuple(Q_COLUMNS),
    "qd": tuple(QD_COLUMNS),
    "qdd": tuple(QDD_COLUMNS),
    "effort": tuple(EFFORT_COLUMNS),
    "wrench": tuple(WRENCH_COLUMNS),
}

#: What a feature set may be given as: a preset name, or ``{"inputs": [...], "targets":
#: [...]}`` (optionally with ``"name"``), or a :class:`FeatureSet`.
FeatureSpec = str | Mapping[str, Any]


@dataclass(frozen=True)
class FeatureSet:
    """Named input and target columns of a model.

    Attributes:
        name: a label (``"effort"``, ``"wrench"`` or ``"custom"``); not compared by
            :meth:`same_columns`.
        inputs: the input column names, in model order (``x[..., i]`` is ``inputs[i]``).
        targets: the target column names, in model order.
    """

    name: str
    inputs: tuple[str, ...]
    targets: tuple[str, ...]

    def __post_init__(self) -> None:
        for role in ("inputs", "targets"):
            cols = tuple(getattr(self, role))
            object.__setattr__(self, role, cols)
            if not cols:
                raise ValueError(f"features.{role}: expected at least one column, got none")
            if unknown := [c for c in cols if c not in SENSOR_COLUMNS]:
                raise ValueError(
                    f"features.{role}: unknown column(s) {unknown}; expected names from"
                    f" torch_payload.datasets.SENSOR_COLUMNS or the groups"
                    f" {', '.join(COLUMN_GROUPS)}"
                )
            if len(set(cols)) != len(cols):
                dup = sorted({c for c in cols if cols.count(c) > 1})
                raise ValueError(f"features.{role}: column(s) {dup} listed more than once")
        if both := sorted(set(self.inputs) & set(self.targets)):
            raise ValueError(
                f"features: column(s) {both} are both inputs and targets; a model cannot"
                f" read what it predicts"
            )

    @property
    def input_dim(self) -> int:
        """Number of input columns."""
        return len(self.inputs)

    @property
    def num_tasks(self) -> int:
        """Number of target columns (one latent GP each)."""
        return len(self.targets)

    def same_columns(self, other: FeatureSet) -> bool:
        """Whether ``other`` reads and predicts the same columns in the same order."""
        return self.inputs == other.inputs and self.targets == other.targets

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/YAML-ready form; :func:`resolve_features` reads it back."""
        return {"name": self.name, "inputs": list(self.inputs), "targets": list(self.targets)}

    def describe(self) -> str:
        """One line for messages: ``'effort' (q_1..qdd_6 -> effort_1..effort_6)``."""
        return (
            f"{self.name!r} ({self.inputs[0]}..{self.inputs[-1]}, {self.input_dim} inputs"
            f" -> {', '.join(self.targets)})"
        )


def _expand(role: str, items: object) -> tuple[str, ...]:
    if isinstance(items, str) or not isinstance(items, Sequence):
        raise ValueError(
            f"features.{role}: expected a list of column or group names, got {items!r}"
        )
    out: list[str] = []
    for item in items:
        if not isinstance(item, str):
            raise ValueError(f"features.{role}: expected column names (str), got {item!r}")
        out.extend(COLUMN_GROUPS.get(item, (item,)))
    return tuple(out)


#: The study's two models (DESIGN.md, study eq. (19)-(24)), and the wrench model with qd.
PRESETS: Final[Mapping[str, FeatureSet]] = {
    "effort": FeatureSet("effort", (*Q_COLUMNS, *QD_COLUMNS, *QDD_COLUMNS), tuple(EFFORT_COLUMNS)),
    "wrench": FeatureSet(
        "wrench", (*Q_COLUMNS, *QDD_COLUMNS, *EFFORT_COLUMNS), tuple(WRENCH_COLUMNS)
    ),
    # qd appended (not inserted), so that the study's 18 inputs keep their places.
    "wrench_qd": FeatureSet(
        "wrench_qd", (*Q_COLUMNS, *QDD_COLUMNS, *EFFORT_COLUMNS, *QD_COLUMNS),
        tuple(WRENCH_COLUMNS),
    ),
}


def resolve_features(spec: FeatureSpec | FeatureSet) -> FeatureSet:
    """A :class:`FeatureSet` from a preset name, a mapping or a :class:`FeatureSet`.

    Raises:
        ValueError: an unknown preset, a mapping without ``inputs``/``targets`` or with
            other keys, an unknown column, a column given twice or in both roles.
    """
    if isinstance(spec, FeatureSet):
        return spec
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise ValueError(
                f"features: unknown preset {spec!r}; expected one of {', '.join(PRESETS)} or"
                f" a mapping {{'inputs': [...], 'targets': [...]}}"
            )
        return PRESETS[spec]
    if isinstance(spec, Mapping):
        keys = set(spec)
        if missing := {"inputs", "targets"} - keys:
            raise ValueError(f"features: mapping lacks {sorted(missing)}; got keys {sorted(keys)}")
        if extra := keys - {"inputs", "targets", "name"}:
            raise ValueError(
                f"features: unknown key(s) {sorted(extra)}; expected inputs, targets, name"
            )
        inputs = _expand("inputs", spec["inputs"])
        targets = _expand("targets", spec["targets"])
        name = spec.get("name")
        if name is None:
            matches = [k for k, p in PRESETS.items() if (p.inputs, p.targets) == (inputs, targets)]
            name = matches[0] if matches else "custom"
        return FeatureSet(str(name), inputs, targets)
    raise ValueError(
        f"features: expected a preset name or a mapping, got {type(spec).__name__}"
    )


def input_std_floor(columns: Sequence[str]) -> torch.Tensor:
    """Per-column std floors (float64, physical units) from ``INPUT_STD_FLOOR``."""
    return torch.tensor([INPUT_STD_FLOOR[COLUMN_UNITS[c]] for c in columns], dtype=torch.float64)


class Standardizer(nn.Module):
    r"""Column-wise affine map to zero mean and unit std: :math:`z = (x - \mu) / \sigma`.

    Args:
        dim: number of columns.
        min_std: ``(dim,)`` or scalar floor on :math:`\sigma` (same units as the data);
            a column whose training std falls below it is divided by the floor instead
            (see ``_settings.INPUT_STD_FLOOR`` for why).

    ``mean`` and ``std`` are buffers (float64 until the module is cast), so they are saved
    in ``state_dict`` and checkpoints. Until :meth:`fit` is called the map is the identity
    and :attr:`fitted` is false.
    """

    mean: torch.Tensor
    std: torch.Tensor
    min_std: torch.Tensor
    _fitted: torch.Tensor

    def __init__(self, dim: int, *, min_std: float | torch.Tensor = TARGET_STD_FLOOR) -> None:
        super().__init__()
        if dim < 1:
            raise ValueError(f"dim: expected >= 1, got {dim}")
        floor = torch.as_tensor(min_std, dtype=torch.float64).expand(dim).clone()
        if not bool((floor > 0).all()):
            raise ValueError(f"min_std: expected > 0, got {floor.tolist()}")
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("std", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("min_std", floor)
        self.register_buffer("_fitted", torch.tensor(False))

    @property
    def dim(self) -> int:
        """Number of columns."""
        return int(self.mean.shape[0])

    @property
    def fitted(self) -> bool:
        """Whether :meth:`fit` has set the statistics (also after a checkpoint load)."""
        return bool(self._fitted)

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> Standardizer:
        """Set mean and std (population std, ``ddof=0`` as sklearn's StandardScaler) from
        training rows ``x: (N, dim)``, N >= 1; computed in float64. Returns ``self``."""
        check_shape("x", x, (self.dim,))
        if x.dim() != 2 or x.shape[0] < 1:
            raise ValueError(f"x: expected (N, {self.dim}) with N >= 1 rows, got {tuple(x.shape)}")
        x64 = x.detach().to(torch.float64)
        mean = x64.mean(0)
        std = x64.std(0, correction=0)
        floor = self.min_std.to(torch.float64)
        self.mean.copy_(mean)
        self.std.copy_(torch.maximum(std, floor))
        self._fitted.fill_(True)
        return self

    def transform(self, x: torch.Tensor) -> torch.Tensor:
        """``(x - mean) / std`` for ``x: (*batch, dim)``, in ``x``'s dtype."""
        check_shape("x", x, (self.dim,))
        return (x - self.mean.to(x)) / self.std.to(x)

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        """``z * std + mean`` for ``z: (*batch, dim)``: back to physical units."""
        check_shape("z", z, (self.dim,))
        return z * self.std.to(z) + self.mean.to(z)

    def inverse_variance(self, var: torch.Tensor) -> torch.Tensor:
        """``var * std**2``: a variance in standardized units back to physical units^2."""
        check_shape("var", var, (self.dim,))
        return var * self.std.to(var) ** 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`transform`."""
        return self.transform(x)


#: The kinds of :class:`InputPreprocessing` (module docstring).
INPUT_PREPROCESSINGS: Final = ("recorded", "causal", "parallel")
#: Where :class:`InputPreprocessing` takes qd from (module docstring): the recorded column,
#: or the backward difference of q.
INPUT_VELOCITIES: Final = ("recorded", "from_q")


def _trajectory_slices(trajectory_id: np.ndarray) -> list[slice]:
    """Runs of equal ids in ``trajectory_id: (N,)`` (a recording in time order)."""
    tid = np.asarray(trajectory_id)
    if len(tid) == 0:
        return []
    edges = np.flatnonzero(tid[1:] != tid[:-1]) + 1
    bounds = np.r_[0, edges, len(tid)]
    return [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]


@dataclass(frozen=True)
class InputPreprocessing:
    """How a model's input (and, for ``"parallel"``, target) values are built from a
    recording (module docstring).

    Attributes:
        kind: ``"recorded"`` (the columns as they are), ``"causal"`` (qdd from the
            backward difference of qd, causally low-passed) or ``"parallel"`` (qdd from the
            backward difference of qd, then every signal column, inputs and targets, through
            the same causal low-pass).
        cutoff_hz: the low-pass cut-off [Hz]; ``None``: unfiltered (``"causal"`` only).
        order: the Butterworth order.
        velocity: ``"recorded"`` (qd as recorded) or ``"from_q"`` (qd the backward
            difference of q, qdd that of the rebuilt qd; ``"causal"`` and ``"parallel"``).
    """

    kind: str = "recorded"
    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ
    order: int = DEFAULT_ORDER
    velocity: str = "recorded"

    def __post_init__(self) -> None:
        if self.kind not in INPUT_PREPROCESSINGS:
            raise ValueError(f"input_preprocessing: expected one of "
                             f"{', '.join(INPUT_PREPROCESSINGS)}, got {self.kind!r}")
        if self.cutoff_hz is not None and not (np.isfinite(self.cutoff_hz)
                                               and self.cutoff_hz > 0):
            raise ValueError(f"input_cutoff_hz: expected a positive cut-off [Hz] or None, got "
                             f"{self.cutoff_hz}")
        if self.velocity not in INPUT_VELOCITIES:
            raise ValueError(f"input_velocity: expected one of {', '.join(INPUT_VELOCITIES)}, "
                             f"got {self.velocity!r}")
        if self.velocity != "recorded" and self.kind == "recorded":
            raise ValueError(f"input_velocity: {self.velocity!r} rebuilds qd and qdd, which "
                             "input_preprocessing 'recorded' does not; use 'causal' or "
                             "'parallel'")
        if self.kind == "parallel" and self.cutoff_hz is None:
            raise ValueError("input_cutoff_hz: expected a positive cut-off [Hz] with "
                             "input_preprocessing 'parallel' (it is the filter), got None")

    @property
    def filters_targets(self) -> bool:
        """Whether the targets (and every other signal column) are low-passed too: then a
        model predicts the *filtered* effort or wrench."""
        return self.kind == "parallel"

    def noise_gain(self, rate_hz: float) -> float:
        r"""The std of white noise after this preprocessing over its std before,
        :math:`\sqrt{\sum_k h_k^2}` (:math:`h` the causal filter's impulse response), for
        the target columns: about 0.40 at 10 Hz, 125 Hz (order 4) for ``"parallel"``; 1
        for the kinds that leave the targets as recorded. From
        :func:`torch_payload.signal.filter_variance_inflation`, its reciprocal square."""
        if not self.filters_targets:
            return 1.0
        return float(1.0 / np.sqrt(filter_variance_inflation(rate_hz, self.cutoff_hz,
                                                             self.order)))

    def to_dict(self) -> dict[str, Any]:
        """Plain form for a checkpoint's data summary; :meth:`from_dict` reads it back."""
        return {"kind": self.kind, "cutoff_hz": self.cutoff_hz, "order": self.order,
                "velocity": self.velocity}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> InputPreprocessing:
        """From :meth:`to_dict`; ``None`` (a checkpoint that predates it): ``"recorded"``."""
        if d is None:
            return cls()
        return cls(str(d.get("kind", "recorded")), d.get("cutoff_hz", DEFAULT_CUTOFF_HZ),
                   int(d.get("order", DEFAULT_ORDER)), str(d.get("velocity", "recorded")))

    def describe(self) -> str:
        """One line for notes: what the model's values are."""
        if self.kind == "recorded":
            return "the recorded columns"
        qd = ("qd from the backward difference of q, qdd from that of qd"
              if self.velocity == "from_q" else "qdd from the backward difference of qd")
        if self.kind == "causal":
            return (f"{qd}, qdd low-passed at {self.cutoff_hz} Hz (causal), the other "
                    "columns as recorded")
        return (f"parallel filtering: {qd}, then every signal (q, qd, qdd, effort, "
                f"wrench; inputs and targets) through the same causal {self.order}th-order "
                f"{self.cutoff_hz} Hz low-pass, restarted at each trajectory")

    def _difference(self, qd: np.ndarray, rate_hz: float) -> np.ndarray:
        d = np.zeros_like(qd, dtype=np.float64)
        d[1:] = np.diff(qd, axis=0) * rate_hz
        return d

    def qd(self, q: np.ndarray, rate_hz: float) -> np.ndarray:
        """``velocity="from_q"``: one trajectory's qd ``(n, 6)`` [rad/s], the backward
        difference of its ``q: (n, 6)`` [rad] (0 at the first sample)."""
        return self._difference(q, rate_hz)

    def qdd(self, qd: np.ndarray, rate_hz: float) -> np.ndarray:
        """The causal qdd ``(n, 6)`` [rad/s^2] of one trajectory's ``qd: (n, 6)`` [rad/s]
        (``"causal"``; for ``"parallel"`` the backward difference before the common
        low-pass of :meth:`apply`)."""
        d = self._difference(qd, rate_hz)
        if self.kind == "parallel" or self.cutoff_hz is None or len(d) == 0:
            return d
        return causal_lowpass(d, rate_hz, self.cutoff_hz, order=self.order, start="zero")

    def lowpass(self, values: np.ndarray, rate_hz: float, trajectory_id: np.ndarray
                ) -> np.ndarray:
        """``values: (N, C)`` (any signals, rows of ``trajectory_id: (N,)`` in time order)
        through this preprocessing's causal low-pass, restarted at rest at each
        trajectory's first sample: what ``"parallel"`` does to a column, e.g. to a quantity
        derived from the recording (a truth, another predictor's residual) that must be
        compared with a parallel-filtered model's output. ``"recorded"``/``"causal"``:
        ``values`` unchanged (a float64 copy)."""
        x = np.array(values, dtype=np.float64)
        if not self.filters_targets or len(x) == 0:
            return x
        assert self.cutoff_hz is not None
        for part in _trajectory_slices(trajectory_id):
            x[part] = causal_lowpass(x[part], rate_hz, self.cutoff_hz, order=self.order,
                                     start="rest")
        return x

    def apply(self, frame: pd.DataFrame, rate_hz: float) -> pd.DataFrame:
        """``frame`` with its columns rebuilt per trajectory (training; a copy), or
        ``frame`` itself for ``"recorded"``. ``"causal"`` rebuilds qdd; ``"parallel"``
        rebuilds qdd and low-passes every column of
        :data:`~torch_payload.datasets.SENSOR_COLUMNS` the frame has (``t`` and the ids
        stay). Rows of a trajectory must be in time order."""
        if self.kind == "recorded":
            return frame
        out = frame.copy()
        qd_cols, qdd_cols = list(QD_COLUMNS), list(QDD_COLUMNS)
        from_q = self.velocity == "from_q"
        cols = ([c for c in SENSOR_COLUMNS if c in frame.columns] if self.kind == "parallel"
                else [*qd_cols, *qdd_cols] if from_q else qdd_cols)
        values = frame[cols].to_numpy(np.float64, copy=True)
        at_qd = [cols.index(c) for c in qd_cols] if from_q else []
        at_qdd = [cols.index(c) for c in qdd_cols]
        source = frame[list(Q_COLUMNS) if from_q else qd_cols].to_numpy(np.float64)
        for _, rows in frame.groupby("trajectory_id", sort=False).indices.items():
            x = values[rows]
            qd = self.qd(source[rows], rate_hz) if from_q else source[rows]
            if from_q:
                x[:, at_qd] = qd
            x[:, at_qdd] = self.qdd(qd, rate_hz)
            if self.kind == "parallel" and len(rows):
                assert self.cutoff_hz is not None
                x = causal_lowpass(x, rate_hz, self.cutoff_hz, order=self.order,
                                   start="rest")
            values[rows] = x
        out[cols] = values
        return out

    def stream(self, rate_hz: float, columns: Sequence[str] = SENSOR_COLUMNS
               ) -> CausalInputs | None:
        """The same, one sample at a time (live); ``None`` for ``"recorded"``."""
        return None if self.kind == "recorded" else CausalInputs(self, rate_hz, columns)


class CausalInputs:
    """:meth:`InputPreprocessing.apply` sample by sample: call :meth:`start` at each
    trajectory's first sample, then ``self(sensors)`` for each sample ``(1, C)`` or ``(C,)``
    (columns ``columns``, which must hold the six qd and the six qdd), which returns it
    with qdd replaced by the causal one and, for ``"parallel"``, every column of
    :data:`~torch_payload.datasets.SENSOR_COLUMNS` among ``columns`` low-passed (one
    :class:`~torch_payload.signal.StreamingLowpass` over them, started at rest on the
    trajectory's first sample, as :func:`~torch_payload.signal.causal_lowpass` in
    training)."""

    def __init__(self, prep: InputPreprocessing, rate_hz: float,
                 columns: Sequence[str] = SENSOR_COLUMNS) -> None:
        self.prep, self.rate_hz = prep, float(rate_hz)
        pos = {c: i for i, c in enumerate(columns)}
        if missing := [c for c in (*QD_COLUMNS, *QDD_COLUMNS) if c not in pos]:
            raise ValueError(f"columns: the causal inputs need qd and qdd, missing {missing}")
        self._from_q = prep.velocity == "from_q"
        if self._from_q and (missing := [c for c in Q_COLUMNS if c not in pos]):
            raise ValueError(f"columns: qd from q needs q, missing {missing}")
        self._q = [pos[c] for c in Q_COLUMNS] if self._from_q else []
        self._qd = [pos[c] for c in QD_COLUMNS]
        self._qdd_np = np.array([pos[c] for c in QDD_COLUMNS])
        self._signals = np.array([pos[c] for c in SENSOR_COLUMNS if c in pos])
        self.start()

    def start(self) -> None:
        """A new trajectory: no previous q or qd, the filter restarted."""
        self._prev: np.ndarray | None = None
        self._prev_q: np.ndarray | None = None
        p = self.prep
        if p.cutoff_hz is None:
            self._lp = None
        elif p.kind == "parallel":
            self._lp = StreamingLowpass(len(self._signals), self.rate_hz, p.cutoff_hz,
                                        order=p.order, start="rest")
        else:
            self._lp = StreamingLowpass(6, self.rate_hz, p.cutoff_hz, order=p.order,
                                        start="zero")

    def __call__(self, sensors: torch.Tensor) -> torch.Tensor:
        row = sensors.reshape(-1).detach().cpu().numpy().astype(np.float64)
        if self._from_q:
            q = row[self._q]
            qd = np.zeros(6) if self._prev_q is None else (q - self._prev_q) * self.rate_hz
            self._prev_q = q
            row[self._qd] = qd
        else:
            qd = row[self._qd]
        d = np.zeros(6) if self._prev is None else (qd - self._prev) * self.rate_hz
        self._prev = qd
        # the row is a float64 copy: rebuilt in numpy and handed back as a tensor (cheaper
        # per sample than torch's indexed assignment)
        if self.prep.kind == "parallel":
            assert self._lp is not None
            row[self._qdd_np] = d
            row[self._signals] = self._lp(row[self._signals])
        else:
            row[self._qdd_np] = d if self._lp is None else self._lp(d)
        return torch.from_numpy(row).reshape(sensors.shape).to(sensors)
