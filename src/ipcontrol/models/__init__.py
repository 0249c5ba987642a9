"""Linear and reduced models of any System (thesis §3.4–3.7): modes of the
constrained dynamics, linearization, model reduction."""

from ipcontrol.models.modes import ModalDecomposition as ModalDecomposition
from ipcontrol.models.modes import constrained_forward_dynamics as constrained_forward_dynamics
from ipcontrol.models.modes import modal_decomposition as modal_decomposition
