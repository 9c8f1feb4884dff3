"""Robot registry: ``list_robots()``, ``load_robot(name)`` -> :class:`Robot`.

Shipped: ``coman_arm`` (MJCF in models/, 4 DOF) and ``iiwa14`` (MuJoCo Menagerie, 7 DOF). Every
robot's base body is fixed; positions in the API are in the base frame (== world for both).
A user's robot (issue 23) is a ``bundle.ModelBundle`` (its MJCF and files as bytes) plus a
``registered.RobotDefinition`` (``convert.py``: the conversion; ``gain_rule.py``: the gains
by rule); ``db.robot_models`` loads those from the database.
"""

from server.learning.robots.registry import clear_robot_cache, list_robots, load_robot
from server.learning.robots.robot import ImpedanceGains, Robot

__all__ = ["ImpedanceGains", "Robot", "clear_robot_cache", "list_robots", "load_robot"]
