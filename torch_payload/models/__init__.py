"""Plain torch/GPyTorch models (no Lightning): the multi-output SVGP, its fast predictor,
the serial effort -> wrench predictor, the Newton–Euler baseline, and regression metrics.

    from torch_payload.models import GPPredictor, SerialPredictor
    effort = GPPredictor("effort", num_inducing=500)      # x = q, qd, qdd -> effort
    # or GPPredictor("effort", 500, prior="rigid_body", urdf="urdf/ur5.urdf"): the GP
    # learns the residual about the URDF's joint torques (models/prior.py)
    effort.initialize(x_train, y_train)                   # standardizers + k-means
    ...train on effort.elbo(x, y, num_data)...
    mean, var = effort.predict(x)                         # physical units (GPyTorch)
    live = effort.precompute()                            # O(M D) mean for one sample
    serial.export("predictor.pt")                         # one file for the robot

The names are imported on first use (PEP 562), so that ``import
torch_payload.models.export`` -- the deployed predictor's loader -- runs where GPyTorch is
not installed; ``from torch_payload.models import X`` works as before.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from torch_payload.models.baseline import NewtonEulerPredictor
    from torch_payload.models.export import DeployedPredictor, export_serial, load_predictor
    from torch_payload.models.fast import FastSVGP
    from torch_payload.models.features import (
        COLUMN_GROUPS,
        PRESETS,
        FeatureSet,
        FeatureSpec,
        Standardizer,
        input_std_floor,
        resolve_features,
    )
    from torch_payload.models.metrics import (
        METRIC_NAMES,
        RegressionAccumulator,
        RegressionMetrics,
        regression_metrics,
    )
    from torch_payload.models.predictor import GPPredictor
    from torch_payload.models.prior import (
        COULOMB_VELOCITY,
        PRIORS,
        RigidBodyPrior,
        check_prior_features,
    )
    from torch_payload.models.serial import PhysicalPredictor, SerialPredictor, WrenchPrediction
    from torch_payload.models.svgp import MultitaskSVGP, kmeans_inducing_points

#: Where each exported name lives (module of this package).
_SOURCES: dict[str, str] = {
    "NewtonEulerPredictor": "baseline",
    "DeployedPredictor": "export",
    "export_serial": "export",
    "load_predictor": "export",
    "FastSVGP": "fast",
    "COLUMN_GROUPS": "features",
    "PRESETS": "features",
    "FeatureSet": "features",
    "FeatureSpec": "features",
    "Standardizer": "features",
    "input_std_floor": "features",
    "resolve_features": "features",
    "METRIC_NAMES": "metrics",
    "RegressionAccumulator": "metrics",
    "RegressionMetrics": "metrics",
    "regression_metrics": "metrics",
    "GPPredictor": "predictor",
    "COULOMB_VELOCITY": "prior",
    "PRIORS": "prior",
    "RigidBodyPrior": "prior",
    "check_prior_features": "prior",
    "PhysicalPredictor": "serial",
    "SerialPredictor": "serial",
    "WrenchPrediction": "serial",
    "MultitaskSVGP": "svgp",
    "kmeans_inducing_points": "svgp",
}

__all__ = [
    "COLUMN_GROUPS",
    "COULOMB_VELOCITY",
    "METRIC_NAMES",
    "PRESETS",
    "PRIORS",
    "DeployedPredictor",
    "FastSVGP",
    "FeatureSet",
    "FeatureSpec",
    "GPPredictor",
    "MultitaskSVGP",
    "NewtonEulerPredictor",
    "PhysicalPredictor",
    "RegressionAccumulator",
    "RegressionMetrics",
    "RigidBodyPrior",
    "SerialPredictor",
    "Standardizer",
    "WrenchPrediction",
    "check_prior_features",
    "export_serial",
    "input_std_floor",
    "kmeans_inducing_points",
    "load_predictor",
    "regression_metrics",
    "resolve_features",
]


def __getattr__(name: str) -> Any:
    source = _SOURCES.get(name)
    if source is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{source}"), name)
    globals()[name] = value  # once imported, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
