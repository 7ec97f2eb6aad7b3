"""The ROS 2 nodes: thin rclpy wrappers around the core objects (one ``*_node`` module per
executable), the lock-step protocol they share (``lockstep``: the plant driver; ``qos``,
``collectors``, ``messages``, ``gates``), their parameter layer (``params``, ``param_tools``;
a simulated plant's in ``plant_params``), and the launcher's process management (``launcher``:
the run; ``launch_env``, ``run_plan``, ``processes``). The only sub-package that imports rclpy;
may import everything below it (``core`` up to ``bag``), never ``cli``.
"""
