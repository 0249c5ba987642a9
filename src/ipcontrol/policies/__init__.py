"""Controllers that know nothing of a task: the joint PD servo, the base pose policy,
Policy Mixing, the receding-horizon controller and the damper; the interface every
controller implements (:mod:`ipcontrol.policies.base`).  The registry of named
controllers is :mod:`ipcontrol.controllers`."""

from ipcontrol.policies.base import Controller as Controller
from ipcontrol.policies.base import ControllerContext as ControllerContext
from ipcontrol.policies.base import ControllerFactory as ControllerFactory
