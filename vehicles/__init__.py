"""Longitudinal vehicle controllers behind one controller interface: the paper's hybrid automaton
and its VDT factor alpha_T.

Pure control logic: numpy only, no I/O (no zenoh, SUMO or simpy).
"""
from vehicles.automaton import Mode, classify, control
from vehicles.controller import Controller
from vehicles.interface import Command, Sensing, VehicleController
from vehicles.kinematics import advance
from vehicles.messages import AppMessage, Outgoing, Received, StateReport
from vehicles.params import DELTA_MAX_M, AutomatonParams
from vehicles.sampled import sampled_control
from vehicles.thresholds import Thresholds, thresholds
from vehicles.vdt import Vdt, VdtParams, VdtSample, variation_coefficient

__all__ = [
    "AppMessage", "AutomatonParams", "Command", "Controller", "DELTA_MAX_M", "Mode", "Outgoing",
    "Received", "Sensing", "StateReport", "Thresholds", "Vdt", "VdtParams", "VdtSample",
    "VehicleController", "advance", "classify", "control", "sampled_control", "thresholds",
    "variation_coefficient",
]
