"""Sensors: what the controller sees instead of the true state (one module each)."""
