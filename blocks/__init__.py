"""Blocks of :mod:`admittance`: the block API and the library of basic blocks.

Everything a user composes a diagram from lives here.  See
:mod:`admittance.blocks.block` for how to write a block of your own.
"""

from importlib.metadata import PackageNotFoundError, version

from .admittance import Admittance, PolicyAdmittance
from .adp_learner import ADPLearner, PolicyState
from .block import (
    Block,
    Continuous,
    Discrete,
    Function,
    Hybrid,
    Parameters,
    Port,
    PortMap,
    Sink,
    Source,
)
from .callable_blocks import FunctionBlock, ODEBlock
from .computed_torque import ComputedTorque
from .constant import Constant
from .environment import CartesianWall, JointDampingStiffness, JointMassDampingStiffness
from .errors import (
    AdmittanceError,
    AlgebraicLoopError,
    BlockDefinitionError,
    BlockError,
    NotStabilizingError,
    SimulationError,
    SimulationInterrupted,
    StopSimulation,
    WiringError,
)
from .evaluate import BlockEvaluation, evaluate_block
from .exploration import ExplorationNoise
from .gain import Gain
from .integrator import Integrator
from .logger import Logger
from .lookup import LookupTable1D
from .observer import MomentumObserver, ObserverGain, observer_gain, observer_transfer
from .pd_gravity import PDGravity
from .pid import PID
from .product import Product
from .rbf import RBFLayer
from .rbf_controller import RBFController
from .relay import Relay
from .robot import Robot
from .robot_model import ArmModel, ArmParameters, generate_arm_model
from .routing import Demux, Mux, Selector, Switch
from .sampled import SampledFunction, ZeroOrderHold
from .saturation import Saturation
from .signal import Signal, Sine
from .state_space import LinearSystem
from .step import Step
from .sum import Sum
from .trajectory import DesiredTrajectory

try:
    __version__ = version("admittance")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "PID",
    "ADPLearner",
    "Admittance",
    "AdmittanceError",
    "AlgebraicLoopError",
    "ArmModel",
    "ArmParameters",
    "Block",
    "BlockDefinitionError",
    "BlockError",
    "BlockEvaluation",
    "CartesianWall",
    "ComputedTorque",
    "Constant",
    "Continuous",
    "Demux",
    "DesiredTrajectory",
    "Discrete",
    "ExplorationNoise",
    "Function",
    "FunctionBlock",
    "Gain",
    "Hybrid",
    "Integrator",
    "JointDampingStiffness",
    "JointMassDampingStiffness",
    "LinearSystem",
    "Logger",
    "LookupTable1D",
    "MomentumObserver",
    "Mux",
    "NotStabilizingError",
    "ODEBlock",
    "ObserverGain",
    "PDGravity",
    "Parameters",
    "PolicyAdmittance",
    "PolicyState",
    "Port",
    "PortMap",
    "Product",
    "RBFController",
    "RBFLayer",
    "Relay",
    "Robot",
    "SampledFunction",
    "Saturation",
    "Selector",
    "Signal",
    "SimulationError",
    "SimulationInterrupted",
    "Sine",
    "Sink",
    "Source",
    "Step",
    "StopSimulation",
    "Sum",
    "Switch",
    "WiringError",
    "ZeroOrderHold",
    "evaluate_block",
    "generate_arm_model",
    "observer_gain",
    "observer_transfer",
]
