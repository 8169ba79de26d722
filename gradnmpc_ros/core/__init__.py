"""The numerical core of gradnmpc_ros: pure numpy, no ROS anywhere below this package."""

from .closed_loop import closed_loop, INTEGRATORS, Plant, Trajectory
from .delay import CommandHistory
from .models import get_model, Model, model_names, ModelError, register_model, UserModel
from .nmpc import GradientNMPC, REFINEMENTS, sensitivity_matrix, TickDiagnostics
from .reference import path_reference, Reference
from .saturation import Saturation
from .systems import DoubleChain, Example, Grimm, PAPER_EXAMPLES, Satellite, Unicycle
from .watchdog import StateWatchdog

__all__ = [
    'closed_loop', 'CommandHistory', 'DoubleChain', 'Example', 'get_model', 'GradientNMPC',
    'Grimm', 'INTEGRATORS',
    'Model', 'model_names', 'ModelError', 'PAPER_EXAMPLES', 'path_reference', 'Plant',
    'Reference', 'REFINEMENTS', 'register_model', 'Satellite', 'Saturation',
    'sensitivity_matrix', 'StateWatchdog',
    'TickDiagnostics', 'Trajectory', 'Unicycle', 'UserModel',
]
