"""The sensor readings a controller's estimator receives (:class:`Measurement`)."""

from ipcontrol.sensors.measurement import Measurement as Measurement
