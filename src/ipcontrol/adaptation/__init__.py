"""Model adaptation (thesis §5.4): corrections of the controller's model measured
during the trial.  Each one can be switched off by name (:data:`ADAPTATIONS`).

Full model (§5.4.1): :class:`RHSOffset` (right-hand-side offset measured at rest),
:class:`InertiaModification` (diagonal offset, off-diagonal scaling of M),
:class:`ContactForceIntegrator` (C_λ Jcᵀ Σ λ_err).

Simplified (lumped-mass) model (§5.4.2): :class:`CoMOffset` (CoM over the observed
CoP at the start), :class:`LinearCoMErrorModel` (fitted offline from quasi-static
trials, :func:`fit_com_error_model`), :class:`CoMKalmanFilter` (per plane: CoM
position, velocity and model error; :func:`tune_kalman_response` sets it to a
response time).
"""

from ipcontrol.adaptation.full_model import (
    ContactForceIntegrator as ContactForceIntegrator,
)
from ipcontrol.adaptation.full_model import (
    InertiaModification as InertiaModification,
)
from ipcontrol.adaptation.full_model import (
    RHSOffset as RHSOffset,
)
from ipcontrol.adaptation.names import ADAPTATION_DESCRIPTIONS as ADAPTATION_DESCRIPTIONS
from ipcontrol.adaptation.names import ADAPTATIONS as ADAPTATIONS
from ipcontrol.adaptation.names import check_adaptation_names as check_adaptation_names
from ipcontrol.adaptation.simplified import CoMKalmanFilter as CoMKalmanFilter
from ipcontrol.adaptation.simplified import CoMOffset as CoMOffset
from ipcontrol.adaptation.simplified import KalmanPlane as KalmanPlane
from ipcontrol.adaptation.simplified import LinearCoMErrorModel as LinearCoMErrorModel
from ipcontrol.adaptation.simplified import fit_com_error_model as fit_com_error_model
from ipcontrol.adaptation.simplified import kalman_response_time as kalman_response_time
from ipcontrol.adaptation.simplified import tune_kalman_response as tune_kalman_response
