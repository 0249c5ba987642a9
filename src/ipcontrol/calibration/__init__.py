"""Calibration and identification of thesis ch. 5 (§5.1-5.3), against simulated rigs
whose truth is known.

* :mod:`~ipcontrol.calibration.rig`: the fixed-pelvis stand, the legs' chains, the
  coprime sinusoids.
* :mod:`~ipcontrol.calibration.kinematic` (§5.1.1), :mod:`~ipcontrol.calibration.recalibrate`
  (§5.1.2), :mod:`~ipcontrol.calibration.joint_load` (§5.2.1),
  :mod:`~ipcontrol.calibration.foot_load` (§5.2.2), :mod:`~ipcontrol.calibration.inertial`
  (§5.3, with :mod:`~ipcontrol.calibration.regressor`).
* :mod:`~ipcontrol.calibration.sensor_loop`: the load cells of §5.2 in a trial, read
  through the fits (``TrialConfig.calibration_from``).

Each procedure returns a :class:`~ipcontrol.calibration.result.CalibrationResult`:
recovered vs true per parameter group, each with its tolerance.
"""

from ipcontrol.calibration.foot_load import FootLoadOptions as FootLoadOptions
from ipcontrol.calibration.foot_load import calibrate_foot_load as calibrate_foot_load
from ipcontrol.calibration.inertial import InertialOptions as InertialOptions
from ipcontrol.calibration.inertial import identify_inertia as identify_inertia
from ipcontrol.calibration.joint_load import JointLoadOptions as JointLoadOptions
from ipcontrol.calibration.joint_load import calibrate_joint_load as calibrate_joint_load
from ipcontrol.calibration.kinematic import KinematicOptions as KinematicOptions
from ipcontrol.calibration.kinematic import calibrate_kinematics as calibrate_kinematics
from ipcontrol.calibration.recalibrate import RecalibrationOptions as RecalibrationOptions
from ipcontrol.calibration.recalibrate import recalibrate as recalibrate
from ipcontrol.calibration.regressor import body_parameters as body_parameters
from ipcontrol.calibration.regressor import regressor as regressor
from ipcontrol.calibration.result import CalibrationResult as CalibrationResult
from ipcontrol.calibration.result import ParameterGroup as ParameterGroup
from ipcontrol.calibration.rig import stand_rig as stand_rig
