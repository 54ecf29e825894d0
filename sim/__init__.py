"""The simulated inspection cell: UR10e, flange tool, sensors, parts and scenes.

Implements the Protocols of :mod:`backend.hardware` with MuJoCo and ray casting.
"""
