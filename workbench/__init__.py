"""workbench: globally optimal operation of a parallel hybrid power train by dynamic programming.

Quick start::

    from workbench import optimize
    result = optimize()                  # default vehicle on the NEDC, the paper's grid
    result.co2_g_per_km, result.reference
"""

from .backward import driveability, required_torques, torque_summary
from .components import Battery, Engine, Motor
from .cycles import DriveCycle
from .dp import OptimizationResult, Settings, conventional_co2, optimize, reference_co2, replay
from .errors import InfeasibleError, InputError, WorkbenchError
from .vehicle import Vehicle

__all__ = ["Battery", "DriveCycle", "Engine", "InfeasibleError", "InputError", "Motor", "OptimizationResult",
           "Settings", "Vehicle", "WorkbenchError", "conventional_co2", "driveability", "optimize", "reference_co2",
           "replay", "required_torques", "torque_summary"]
__version__ = "0.1.0"
