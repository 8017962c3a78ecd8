"""Signal processing of recorded robot signals: one place for every filter.

- :mod:`~torch_payload.signal.zero_phase`: zero-phase Butterworth low-pass and
  differentiation, for batch identification (needs the whole recording).
- :mod:`~torch_payload.signal.causal`: the same low-pass forwards only, vectorised over a
  recording or one sample at a time (:class:`StreamingLowpass`), for online estimation.
"""

from torch_payload.signal.causal import (
    StreamingLowpass,
    causal_lowpass,
    filter_variance_inflation,
    start_up_time,
)
from torch_payload.signal.zero_phase import (
    DEFAULT_CUTOFF_HZ,
    DEFAULT_ORDER,
    butter_sos,
    differentiate,
    lowpass,
    lowpass_padlen,
    lowpass_segments,
)

__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_ORDER",
    "StreamingLowpass",
    "butter_sos",
    "causal_lowpass",
    "differentiate",
    "filter_variance_inflation",
    "lowpass",
    "lowpass_padlen",
    "lowpass_segments",
    "start_up_time",
]
