"""Khepera II over serial: protocol (pure), transport (pyserial), driver core, nodes."""
