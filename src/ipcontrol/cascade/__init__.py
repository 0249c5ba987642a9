"""The Informed Priority Control cascade (thesis §4.5) and the bongo-board controller."""

from ipcontrol.cascade.core import BuildEvent as BuildEvent
from ipcontrol.cascade.core import Cascade as Cascade
from ipcontrol.cascade.core import Level as Level
from ipcontrol.cascade.core import ModelSpec as ModelSpec
