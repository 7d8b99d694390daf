"""Encircle's transport contract in Python: payloads, services, a reference plant and an observer.

    import encircle
    config = encircle.domain.domain("my-run")           # iceoryx2 Config of the run
    params = encircle.ServiceParams(n=3, lockstep=True)  # every service's creation parameters
    plant = encircle.Plant("my-run", encircle.Scenario.of_run("my-run"))
    plant.run()
"""

from . import payloads
from .agent import Agent, Command
from .contract import check_contract
from . import domain
from .domain import (NoRun, ServiceParams, UnsafeRuntimeDir, create_node, find_run, open_control, open_fault,
                     open_lifecycle, open_setpoint, open_setpoint_event, open_state, prefix_for, run_dir,
                     runtime_root)
from .observer import Observer
from .payloads import (MAX_UAVS, NO_SETPOINT, NO_UAV, PLANT, FaultCommand, FaultKind, LifecycleEvent,
                       LifecycleKind, Setpoint, SetpointKind, SolveStatus, StateHeader, SwarmState, TargetState,
                       UavState, control, flags, run_flags, setpoint_flags)
from .plant import Plant, StartupTimeout
from .scenario import Scenario, ScenarioError
from .vehicles import UnsupportedScenario, Vehicles

__all__ = [
    "payloads", "Agent", "Command", "check_contract", "NoRun", "ServiceParams", "UnsafeRuntimeDir", "create_node",
    "domain", "find_run", "open_control", "open_fault", "open_lifecycle", "open_setpoint", "open_setpoint_event",
    "open_state", "prefix_for", "run_dir", "runtime_root",
    "Observer", "MAX_UAVS", "NO_SETPOINT", "NO_UAV", "PLANT", "FaultCommand", "FaultKind", "LifecycleEvent",
    "LifecycleKind", "Setpoint", "SetpointKind", "SolveStatus", "StateHeader", "SwarmState", "TargetState", "UavState",
    "control", "flags", "run_flags", "setpoint_flags", "Plant", "StartupTimeout", "Scenario",
    "ScenarioError", "UnsupportedScenario", "Vehicles",
]
