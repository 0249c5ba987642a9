"""The plant simulation: a 1 kHz control loop over a sub-stepped MuJoCo plant, with
disturbances, sensor imperfections, state estimation and failure detection."""

from ipcontrol.sim.config import ESTIMATORS as ESTIMATORS
from ipcontrol.sim.config import SIGNALS as SIGNALS
from ipcontrol.sim.config import FailureThresholds as FailureThresholds
from ipcontrol.sim.config import Push as Push
from ipcontrol.sim.config import SignalNoise as SignalNoise
from ipcontrol.sim.config import TrialConfig as TrialConfig
from ipcontrol.sim.config import config_from_dict as config_from_dict
from ipcontrol.sim.config import default_config as default_config
from ipcontrol.sim.result import FAILURE_REASONS as FAILURE_REASONS
from ipcontrol.sim.result import SUMMARY_KEYS as SUMMARY_KEYS
from ipcontrol.sim.result import TrialResult as TrialResult
from ipcontrol.sim.runner import run_trial as run_trial
from ipcontrol.sim.trace import Trace as Trace
