"""Discrete-event IEEE 802.11p / WSMP network model on SimPy (no SUMO, no zenoh, no vehicles)."""
