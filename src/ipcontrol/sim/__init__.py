"""The plant simulation: a 1 kHz control loop over a sub-stepped MuJoCo plant, with
disturbances, sensor imperfections, state estimation and failure detection.

:func:`simulate` is handed the controller (an object or a factory); it knows no
controller names (:func:`ipcontrol.run_trial` resolves a name through
:mod:`ipcontrol.controllers`)."""

from ipcontrol.sim.config import ESTIMATORS as ESTIMATORS
from ipcontrol.sim.config import SIGNALS as SIGNALS
from ipcontrol.sim.config import FailureThresholds as FailureThresholds
from ipcontrol.sim.config import Push as Push
from ipcontrol.sim.config import SignalNoise as SignalNoise
from ipcontrol.sim.config import TrialConfig as TrialConfig
from ipcontrol.sim.config import config_from_dict as config_from_dict
from ipcontrol.sim.config import default_config as default_config
from ipcontrol.sim.context import controller_context as controller_context
from ipcontrol.sim.context import model_errors_for as model_errors_for
from ipcontrol.sim.context import plant_world_for as plant_world_for
from ipcontrol.sim.result import FAILURE_REASONS as FAILURE_REASONS
from ipcontrol.sim.result import SUMMARY_KEYS as SUMMARY_KEYS
from ipcontrol.sim.result import TrialResult as TrialResult
from ipcontrol.sim.runner import model_provenance as model_provenance
from ipcontrol.sim.runner import simulate as simulate
from ipcontrol.sim.trace import Trace as Trace
