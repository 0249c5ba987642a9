"""Linear and reduced models of any System (thesis §3.4–3.7): modes of the
constrained dynamics, linearization, features and action bases, model reduction,
nonlinear (relinearized and LWR-blended) models, a cache, exports."""

from ipcontrol.models.actions import ActionBasis as ActionBasis
from ipcontrol.models.actions import builtin_action as builtin_action
from ipcontrol.models.actions import design_basis as design_basis
from ipcontrol.models.actions import min_inertia_basis as min_inertia_basis
from ipcontrol.models.actions import resolve_actions as resolve_actions
from ipcontrol.models.cache import BuildRecord as BuildRecord
from ipcontrol.models.cache import ModelCache as ModelCache
from ipcontrol.models.eigen import BoardTiltMode as BoardTiltMode
from ipcontrol.models.eigen import Mode as Mode
from ipcontrol.models.eigen import board_tilt_mode as board_tilt_mode
from ipcontrol.models.eigen import eigen_analysis as eigen_analysis
from ipcontrol.models.features import FEATURE_SETS as FEATURE_SETS
from ipcontrol.models.features import Feature as Feature
from ipcontrol.models.features import FeatureContext as FeatureContext
from ipcontrol.models.features import FeatureMap as FeatureMap
from ipcontrol.models.features import FeatureSet as FeatureSet
from ipcontrol.models.features import builtin_features as builtin_features
from ipcontrol.models.features import feature_sets as feature_sets
from ipcontrol.models.features import pose_features as pose_features
from ipcontrol.models.features import register_feature_set as register_feature_set
from ipcontrol.models.features import resolve_features as resolve_features
from ipcontrol.models.library import ModelLibrary as ModelLibrary
from ipcontrol.models.library import Relinearizer as Relinearizer
from ipcontrol.models.linearize import LinearModel as LinearModel
from ipcontrol.models.linearize import linearize as linearize
from ipcontrol.models.linearize import linearize_continuous as linearize_continuous
from ipcontrol.models.modes import ModalDecomposition as ModalDecomposition
from ipcontrol.models.modes import constrained_forward_dynamics as constrained_forward_dynamics
from ipcontrol.models.modes import modal_decomposition as modal_decomposition
from ipcontrol.models.reduce import Inflation as Inflation
from ipcontrol.models.reduce import ReducedModel as ReducedModel
from ipcontrol.models.reduce import project_linear_model as project_linear_model
from ipcontrol.models.reduce import reduce as reduce
