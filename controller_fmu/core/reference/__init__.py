"""The reference implementation: one sample of ``docs/algorithm.md``, written to be read.

Each step of the sample, and each guard and decision that acts in it, is one pure
function, under the equation it computes (the paper's numbers; D1-D25 are the
decisions of ``docs/algorithm.md``, where each is argued once).  They work on every
channel at once, on arrays of shape ``(n,)`` (the adaptive gains as ``K`` and their
regressors as ``phi``, shape ``(4, n)``: rows ``k1 .. k4`` and
``phi = [r(t), r(t-1), du(t-1), f0hat(t+1)]``); the estimation half (D19, steps 1-4) is
:mod:`.estimate`, the control half (steps 5-8, D17, D21-D24) :mod:`.control`, the supervisor
(step 9, D25: the delay bank, the evidence, the conservative law) :mod:`.supervise`, and the network
of steps 3 and 4 :mod:`controller_fmu.core.network` (eqs. 29-38).
:class:`~.controller.ReferenceController` composes them in the order
of the sample, in one readable :meth:`~.controller.ReferenceController.step`.

This is the statement the two fast steps are tested against: the Python core
(:class:`~controller_fmu.core.controller.HyperstableController`, whose per-channel
kernels in :mod:`controller_fmu.core._kernels` each compute one function of this package) and the C step of
the native FMU (its kernels and its whole step), over long random and closed-loop runs.
Clear before fast: about 130 us per sample (n = 2) instead of 35.

References
----------
.. [1] ``docs/algorithm.md`` of this project (steps 1-9, D1-D25).
.. [2] L. Ljung, T. Soderstrom, *Theory and Practice of Recursive Identification*,
   MIT Press, 1983, ch. 2 (step 1).
.. [3] P. A. Ioannou, J. Sun, *Robust Adaptive Control*, 1996, sections 4.3 and 8.5
   (normalisation, leakage, dead zone, projection: D8, D12).
"""
from .control import (BOOST_DOWN, BOOST_FORGETTING, BOOST_UP, RING_FORGETTING, RING_LAG1, RING_LAG2, RING_MIN,
                      adapt_gains, backoff_update, boost_update, boosted, control_errors, control_law, guarded_gain,
                      integral_update, limit_step, ring_update, spr_gain)
from .controller import ReferenceController
from .estimate import (bound_covariance, network_input, predict_modelling_error, predict_reference,
                       prediction_error, project, rls_correct, smoothness, training_target)

__all__ = ["ReferenceController", "predict_reference", "smoothness", "prediction_error",
           "rls_correct", "bound_covariance", "project", "training_target", "network_input",
           "predict_modelling_error", "control_errors", "spr_gain", "ring_update", "guarded_gain", "adapt_gains",
           "boost_update", "boosted", "integral_update", "control_law", "limit_step", "backoff_update",
           "RING_FORGETTING", "RING_LAG1", "RING_LAG2", "RING_MIN", "BOOST_UP", "BOOST_DOWN", "BOOST_FORGETTING"]
