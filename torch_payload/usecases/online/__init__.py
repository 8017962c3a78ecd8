"""Online identification over a recording, sample by sample, as the robot would run it.

    from torch_payload.usecases.online import run_online
    run = run_online("data/payload.parquet", calibration="data/gripper.parquet")
    run.final.mass, run.convergence[0]["mass_2pct_s"], run.update_us_median

What happens per sample (:func:`run_online`):

1. Preprocessing, *causal* (:func:`causal_preprocess`). :func:`torch_payload.usecases.identify.
   preprocess` filters forwards and backwards (zero phase), which needs the future of the
   signal: a robot cannot do that while it moves. Here the same Butterworth low-pass
   (:data:`~torch_payload.signal.DEFAULT_CUTOFF_HZ`, :data:`~torch_payload.signal.
   DEFAULT_ORDER`) runs forwards only (:class:`StreamingLowpass`). qdd is the central
   difference of qd, which is centred one sample back; so every signal is taken one sample
   back too, and the estimate available at sample n describes sample n - 1.
   ``filtering="regressor"`` (default): *parallel filtering*, as in the batch
   identification: the rows of step 2 are built from the recorded q, qd (and that qdd),
   then the rows and the measurements pass through the same causal low-pass, started from
   zero (the first sample of a trajectory gives no row: its qdd would need the velocity
   before it). A linear filter applied to both sides of a linear equation keeps it exact, so on
   noise-free data the filter costs nothing but its lag. ``"signals"``: the older way, q,
   qd, the efforts and the wrench low-passed first (started at rest on the first sample)
   and the rows built from the filtered signals; the filter does not commute with the
   model's nonlinearity, the joints' sign(qd) friction above all, which costs the effort
   route a factor of several in convergence time (``benchmarks/online.py``).
   The filter, the kinematics and the regressor act sample by sample; here they run
   vectorised over the recording for speed, which gives exactly the numbers a per-sample
   loop would (:class:`StreamingLowpass` is tested against the vectorised filter).
2. Rows: the F/T route (``source="wrench"``): the Newton–Euler regressor of the measurement
   frame plus six constant F/T offsets, against the wrench minus the calibrated gripper's
   (``phi_gripper`` from a batch calibration, :func:`calibrate`); the effort route
   (``source="effort"``): the payload's joint-torque regressor plus the friction regressor
   (with the calibration's Coulomb smoothing), against the efforts minus the URDF model's
   torques, with the friction's prior from the calibration; the physics in one recursive
   Newton–Euler pass (:class:`~torch_payload.kinematics.ChainDynamics`, ~0.6 ms a sample).
   For efforts imported as currents times torque constants (``effort_model="auto"``) the
   effort route subtracts the robot model calibrated on the calibration recording instead
   (:mod:`~torch_payload.usecases.online.calibrated`: its drive gains, from the arm's own
   weight, scale the payload's torques; the friction unknowns are its change).
3. One :meth:`~torch_payload.rigid_body.recursive.RecursiveEstimator.update` (RLS or RTLS,
   stabilised forgetting, CUSUM change detection with a covariance boost).

At the end, with ground truth in the metadata, :attr:`OnlineRun.convergence` gives for each
segment (the recording, or the parts before/after a payload swap) the seconds until the
mass stayed within 2 % and 1 % and the centre of mass within 5 mm of the truth, and
:attr:`OnlineRun.detections` the time each swap took to be noticed.
"""

from torch_payload.usecases.online._constants import (
    MASS_TOLERANCES_PCT,
    MIN_EFFORT_NOISE_STD,
    MIN_WRENCH_NOISE_STD,
    SESSION_REOPEN_S,
    SWAP_KEY,
)
from torch_payload.usecases.online.calibration import Calibration, calibrate
from torch_payload.usecases.online.run import OnlineRun, run_online, time_to_stay_within
from torch_payload.usecases.online.signals import OnlineSignals, causal_preprocess
from torch_payload.usecases.online.swap import swap_payload

__all__ = [
    "MASS_TOLERANCES_PCT",
    "MIN_EFFORT_NOISE_STD",
    "MIN_WRENCH_NOISE_STD",
    "SESSION_REOPEN_S",
    "SWAP_KEY",
    "Calibration",
    "OnlineRun",
    "OnlineSignals",
    "calibrate",
    "causal_preprocess",
    "run_online",
    "swap_payload",
    "time_to_stay_within",
]
