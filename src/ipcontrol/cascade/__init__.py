"""The Informed Priority Control cascade (thesis §4.5): levels, their model specs and the
building of every model of the loop beneath a level.  Task assemblies live in
:mod:`ipcontrol.tasks`."""

from ipcontrol.cascade.core import BuildEvent as BuildEvent
from ipcontrol.cascade.core import Cascade as Cascade
from ipcontrol.cascade.core import Level as Level
from ipcontrol.cascade.core import LoopBeneath as LoopBeneath
from ipcontrol.cascade.core import ModelBuilder as ModelBuilder
from ipcontrol.cascade.core import ModelSpec as ModelSpec
from ipcontrol.cascade.core import model_fingerprint as model_fingerprint
