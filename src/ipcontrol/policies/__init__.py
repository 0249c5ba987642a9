"""Controllers (policies) that turn measurements into joint torques."""

from ipcontrol.policies.registry import controller_names as controller_names
from ipcontrol.policies.registry import make_controller as make_controller
