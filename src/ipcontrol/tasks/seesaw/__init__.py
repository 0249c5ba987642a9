"""The seesaw task (thesis §6.1): the Policy Mixing controller's settings in each
scenario (:mod:`~ipcontrol.tasks.seesaw.options`) and the scenarios themselves as
plain data (:mod:`~ipcontrol.tasks.seesaw.scenarios`).  The mixing controller's
options for a plank under the feet are ``MixingOptions.seesaw``
(:class:`~ipcontrol.policies.mixing.plank_options.SeesawOptions`)."""

from ipcontrol.tasks.seesaw.options import mixing_options as mixing_options
from ipcontrol.tasks.seesaw.options import settings as settings
from ipcontrol.tasks.seesaw.scenarios import SCENARIOS as SCENARIOS
from ipcontrol.tasks.seesaw.scenarios import TROUBLES as TROUBLES
from ipcontrol.tasks.seesaw.scenarios import Scenario as Scenario
from ipcontrol.tasks.seesaw.scenarios import default_scenario as default_scenario
