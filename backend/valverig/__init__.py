"""valverig: supervisory software of a hydraulic HIL test rig for quarter-turn valve actuators."""

__version__ = "0.1.0"
