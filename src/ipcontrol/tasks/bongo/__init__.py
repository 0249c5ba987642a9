"""The bongo-board task (thesis §6.2-6.3): the ``rhc`` controller, its options, reference
pose, task features, task policy, task models and observer.

Modules: :mod:`.options` (:class:`BongoOptions`), :mod:`.reference` (reference pose,
features, state costs), :mod:`.task_policy` (the receding-horizon level),
:mod:`.observer`, :mod:`.models` (relinearized and library task models),
:mod:`.full_state` (the full-state task model), :mod:`.controller` (:class:`BongoController`).
"""

from ipcontrol.tasks.bongo.controller import BongoController as BongoController
from ipcontrol.tasks.bongo.controller import roller_damper as roller_damper
from ipcontrol.tasks.bongo.options import BongoOptions as BongoOptions
from ipcontrol.tasks.bongo.options import DamperOptions as DamperOptions
from ipcontrol.tasks.bongo.options import HorizonOptions as HorizonOptions
from ipcontrol.tasks.bongo.options import ObserverOptions as ObserverOptions
from ipcontrol.tasks.bongo.options import TaskModelOptions as TaskModelOptions
from ipcontrol.tasks.bongo.reference import balanced_reference as balanced_reference
from ipcontrol.tasks.bongo.reference import state_weights as state_weights
from ipcontrol.tasks.bongo.reference import task_features as task_features
from ipcontrol.tasks.bongo.task_policy import TaskPolicy as TaskPolicy
