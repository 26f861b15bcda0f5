"""Simulated ArduPilot-Rover boat autopilots: hull dynamics, autopilot behaviour, SITL host.

Builds on `bridge` only; never imports `swarm_planner`.
"""
