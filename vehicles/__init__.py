"""Longitudinal vehicle controllers: the paper's hybrid automaton with its VDT factor alpha_T,
ACC, CACC and open-loop excitation, behind one controller interface.

Pure control logic: numpy only, no I/O (no zenoh, SUMO or simpy).
"""
from vehicles.acc import Acc, AccParams
from vehicles.actuator import ActuatorLag
from vehicles.automaton import Mode, classify, control
from vehicles.cacc import Cacc, CaccParams
from vehicles.controller import Controller
from vehicles.interface import Command, Sensing, VehicleController
from vehicles.kinematics import advance
from vehicles.limits import VehicleLimits
from vehicles.messages import AppMessage, Outgoing, Received, StateReport
from vehicles.open_loop import OpenLoop
from vehicles.params import DELTA_MAX_M, AutomatonParams
from vehicles.sampled import sampled_control
from vehicles.thresholds import Thresholds, thresholds
from vehicles.vdt import Vdt, VdtParams, VdtSample, variation_coefficient

__all__ = [
    "Acc", "AccParams", "ActuatorLag", "AppMessage", "AutomatonParams", "Cacc", "CaccParams",
    "Command", "Controller", "DELTA_MAX_M", "Mode", "OpenLoop", "Outgoing", "Received", "Sensing",
    "StateReport", "Thresholds", "Vdt", "VdtParams", "VdtSample", "VehicleController",
    "VehicleLimits", "advance", "classify", "control", "sampled_control", "thresholds",
    "variation_coefficient",
]
