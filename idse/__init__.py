"""IDSE: integrated design and simulation environment for a free-base manipulator (Zhong & Emami)."""

__version__ = "0.1.0"
