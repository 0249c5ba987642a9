"""State estimation: the controller's view of the state, from the sensors (thesis §5)."""

from ipcontrol.estimation.kinematic import EstimatedState as EstimatedState
from ipcontrol.estimation.kinematic import KinematicEstimator as KinematicEstimator
from ipcontrol.estimation.kinematic import TruthEstimator as TruthEstimator
