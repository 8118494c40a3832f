"""robot_safety: force-control safety filters (CBF family and GPRaCBF) for robots in contact.

Implements Kim, Iturrate, Langaa & Sloth, "Safe robust adaptive control under both parametric
and nonparametric uncertainty", Advanced Robotics 38(5), 2024, on the paper's 1-D contact plant
and on a 7-DoF Franka Panda simulated in Pinocchio.
"""

__version__ = "0.1.0"
