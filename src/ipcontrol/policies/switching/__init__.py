"""The mode-switching task policy, free of any task (thesis §4.11, §6.3.1): the hybrid
linear model (:mod:`.hybrid`), viability and the minimax DP over a grid (:mod:`.grid`),
the SVM decision plane (:mod:`.plane`) and the switching level (:mod:`.level`).  The
bongo-board assembly is :mod:`ipcontrol.tasks.bongo.switch`."""

from ipcontrol.policies.switching.grid import AffineHybrid as AffineHybrid
from ipcontrol.policies.switching.grid import DPResult as DPResult
from ipcontrol.policies.switching.grid import Grid as Grid
from ipcontrol.policies.switching.grid import ViabilityResult as ViabilityResult
from ipcontrol.policies.switching.grid import minimax_dp as minimax_dp
from ipcontrol.policies.switching.grid import viable_cells as viable_cells
from ipcontrol.policies.switching.hybrid import AffineFit as AffineFit
from ipcontrol.policies.switching.hybrid import HybridModel as HybridModel
from ipcontrol.policies.switching.hybrid import fit_affine as fit_affine
from ipcontrol.policies.switching.level import SwitchingPolicy as SwitchingPolicy
from ipcontrol.policies.switching.plane import DecisionPlane as DecisionPlane
from ipcontrol.policies.switching.plane import fit_plane as fit_plane
