"""The use cases: what a user of the library does with a recording, built on the layers
below (rigid_body, signal, kinematics, datasets; sim, models and lightning where a use case
simulates or predicts).

- :mod:`~torch_payload.usecases.identify`: batch identification of a payload, from the
  F/T sensor or the joint efforts (:func:`identify_payload`).
- :mod:`~torch_payload.usecases.effort_delay`: the lag of the recorded efforts behind the
  motion, estimated and undone (:func:`estimate_effort_delay`, :func:`shift_effort`).
- :mod:`~torch_payload.usecases.effort_isolation`: the payload isolated through a learned
  effort model, its std with the model's correlated error (:func:`isolate_payload`).
- :mod:`~torch_payload.usecases.online`: the same sample by sample, causal, with payload
  change detection (:func:`run_online`).
- :mod:`~torch_payload.usecases.tare`: re-zero a drifting F/T sensor at rest
  (:func:`tare_at_rest`).
- :mod:`~torch_payload.usecases.live`: the study's live test of the learned route
  (:func:`run_live`).
- :mod:`~torch_payload.usecases.report`: one self-contained HTML report
  (:func:`write_report`).

The modules are imported on use (``from torch_payload.usecases.identify import ...``), so
that importing this package does no work.
"""

__all__: list[str] = []
