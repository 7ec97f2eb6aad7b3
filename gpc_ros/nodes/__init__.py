"""The ROS 2 nodes: thin rclpy wrappers around the core objects (one ``*_node`` module per
executable), the lock-step protocol they share (``lockstep``), their parameter layer
(``params``, ``param_tools``), and the launcher's process management (``launcher``: the run
plan, the node processes and their monitor). The only sub-package that imports rclpy; may
import everything below it (``core`` up to ``bag``), never ``cli``.
"""
