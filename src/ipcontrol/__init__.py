"""ipcontrol: Informed Priority Control and automatic model reduction for
force-controlled humanoids, after S. O. Anderson, "The Design of Control
Architectures for Force-Controlled Humanoids Performing Dynamic Tasks"
(CMU-RI-TR-13-14, 2013)."""

from importlib.metadata import PackageNotFoundError, version

from ipcontrol.errors import InvalidChoice as InvalidChoice
from ipcontrol.errors import InvalidValue as InvalidValue
from ipcontrol.errors import IPControlError as IPControlError
from ipcontrol.errors import SimulationError as SimulationError

try:
    __version__ = version("ipcontrol")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+local"
