"""hullscan: sensing-driven robotic NDT inspection of parts without a digital twin."""

__version__ = "0.1.0"
