"""Systems: anything that maps (state, input held over an interval) → next state
(DESIGN.md, "The central abstraction"; thesis eq. 4.1).

The plant is a :class:`PlantSystem` (input: actuator torques); a System closed by a
policy is a :class:`ClosedLoop` (input: the policy's command).  Linearization and
model reduction (:mod:`ipcontrol.models`) work on any System.
"""

from ipcontrol.systems.base import ConstraintValues as ConstraintValues
from ipcontrol.systems.base import System as System
from ipcontrol.systems.base import SystemState as SystemState
from ipcontrol.systems.closed_loop import ClosedLoop as ClosedLoop
from ipcontrol.systems.closed_loop import CommandPolicy as CommandPolicy
from ipcontrol.systems.fingerprint import model_fingerprint as model_fingerprint
from ipcontrol.systems.fingerprint import object_fingerprint as object_fingerprint
from ipcontrol.systems.parallel import step_many as step_many
from ipcontrol.systems.plant import PlantSystem as PlantSystem
