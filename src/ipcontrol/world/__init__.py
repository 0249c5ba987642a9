"""The humanoid and its task worlds (thesis §1.1, §3.2, §6.1.1, §6.2)."""

from ipcontrol.world.humanoid import ACTUATED_JOINTS as ACTUATED_JOINTS
from ipcontrol.world.model_errors import MASS_ERROR_SCOPES as MASS_ERROR_SCOPES
from ipcontrol.world.model_errors import ModelErrors as ModelErrors
from ipcontrol.world.model_errors import draw_model_errors as draw_model_errors
from ipcontrol.world.stance import Stance as Stance
from ipcontrol.world.stance import StanceSpec as StanceSpec
from ipcontrol.world.world import BODY_ALIASES as BODY_ALIASES
from ipcontrol.world.world import PropState as PropState
from ipcontrol.world.world import World as World
from ipcontrol.world.worlds import PLANTS as PLANTS
from ipcontrol.world.worlds import TASKS as TASKS
from ipcontrol.world.worlds import PhysicsOptions as PhysicsOptions
from ipcontrol.world.worlds import WorldDescription as WorldDescription
from ipcontrol.world.worlds import world_xml as world_xml
