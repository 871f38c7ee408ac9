"""The paper's hybrid automaton for longitudinal control and its VDT factor alpha_T.

Pure control logic: numpy only, no I/O (no zenoh, SUMO or simpy).
"""
from vehicles.automaton import Mode, classify, control
from vehicles.controller import Command, Controller, Sensing, StateReport
from vehicles.kinematics import advance
from vehicles.params import DELTA_MAX_M, AutomatonParams
from vehicles.sampled import sampled_control
from vehicles.thresholds import Thresholds, thresholds
from vehicles.vdt import Vdt, VdtParams, VdtSample, variation_coefficient

__all__ = [
    "AutomatonParams", "Command", "Controller", "DELTA_MAX_M", "Mode", "Sensing", "StateReport",
    "Thresholds", "Vdt", "VdtParams", "VdtSample", "advance", "classify", "control",
    "sampled_control", "thresholds", "variation_coefficient",
]
