"""Numerical knobs of :mod:`torch_payload.models`, in one place, each with its reason.

The project's DESIGN.md names a ``torch_payload.settings`` module for knobs like these; it
does not exist yet and is outside this subpackage, so the GP knobs live here until it does.
GPyTorch's own jitter (``gpytorch.settings.variational_cholesky_jitter``: 1e-4 in float32,
1e-6 in float64) is used as it is, and read back from the model where the fast path needs it.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Final

__all__ = [
    "CONJUGATE_NOISE_ITERATIONS",
    "CONJUGATE_NOISE_RTOL",
    "DEFAULT_NOISE_FLOOR",
    "INPUT_STD_FLOOR",
    "KMEANS_BATCH_SIZE",
    "KMEANS_MAX_ROWS",
    "PREDICT_CHUNK_ROWS",
    "TARGET_STD_FLOOR",
]

#: Smallest standard deviation a standardizer divides by, per column unit (physical units).
#: A column that varies less than this over the training rows carries nothing the sensors
#: can resolve: on Cartesian paths without orientation change q_5 stays at -pi/2 within
#: 1e-6 rad. Dividing by such a std turns numerical noise into O(1) GP inputs and makes
#: any later deviation (a new trajectory) a huge extrapolation. The floors sit just above
#: the resolution of the sensors being modelled: the UR5 encoder step 2 pi / 2^18 = 2.4e-5
#: rad, velocity noise ~3e-3 rad/s (torch_payload.sim.noise "realistic"), effort noise
#: 0.06-0.3 N m, F/T noise 0.1 N / 5e-3 N m. They are an order below those noise levels, so
#: that a column that does vary is never touched.
INPUT_STD_FLOOR: Final[Mapping[str, float]] = MappingProxyType(
    {"rad": 1e-4, "rad/s": 1e-4, "rad/s^2": 1e-3, "N m": 1e-3, "N": 1e-2, "1": 1e-6, "s": 1e-6}
)

#: Targets only set the scale of the GP's outputs, so any positive std works; this floor
#: guards against division by zero on a constant target column (e.g. tz = 0 exactly).
TARGET_STD_FLOOR: Final = 1e-12

#: Lower bound of the likelihood's noise variance, in standardized target units (a
#: fraction 1e-4 of a target's variance, i.e. 1 % of its std). Without a floor the ELBO of
#: noise-free simulated data drives the noise to 0 and the Cholesky factors of training
#: break down; 1e-4 is also GPyTorch's float32 jitter, below which float32 cannot resolve.
DEFAULT_NOISE_FLOOR: Final = 1e-4

#: k-means of the inducing points runs on at most this many training rows (a random subset):
#: MiniBatchKMeans' cost is linear in rows, and 100,000 rows place 2,100 centres well.
KMEANS_MAX_ROWS: Final = 100_000

#: MiniBatchKMeans mini-batch size. scikit-learn's default is 1024; with k centres the
#: batch should be several times k for stable centres, so the larger of the two is used.
KMEANS_BATCH_SIZE: Final = 4096

#: Rows per chunk in batched prediction through GPyTorch: a chunk costs rows x
#: num_inducing x num_tasks kernel entries (4,096 x 2,100 x 6 floats = 200 MB in float32).
PREDICT_CHUNK_ROWS: Final = 4096

#: The closed-form q(u) update (:meth:`MultitaskSVGP.conjugate_update`) iterates the noise
#: to its optimum, each iteration O(M) per output (EM: it never lowers the ELBO). From a
#: start 10x off the fixed point, 50-100 iterations bring it within 1e-6 when the noise
#: dominates the residual; the cap only bounds a slow tail.
CONJUGATE_NOISE_ITERATIONS: Final = 500
CONJUGATE_NOISE_RTOL: Final = 1e-6
