"""Robot registry: ``list_robots()``, ``load_robot(name)`` -> :class:`Robot`.

Shipped: ``coman_arm`` (MJCF in models/, 4 DOF) and ``iiwa14`` (MuJoCo Menagerie, 7 DOF). Every
robot's base body is fixed; positions in the API are in the base frame (== world for both).
"""

from server.learning.robots.registry import clear_robot_cache, list_robots, load_robot
from server.learning.robots.robot import ImpedanceGains, Robot

__all__ = ["ImpedanceGains", "Robot", "clear_robot_cache", "list_robots", "load_robot"]
