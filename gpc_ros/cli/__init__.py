"""The ``gpc-ros`` command line: the entry point (``main``) and one module per subcommand
(``analyze``, its text and figures in ``analyze_output``, ``bag``, ``identify``, ``param``,
``run``; ``bag_play`` starts the bag player node). The top of the import order: may import
every sub-package, ``nodes`` included (only lazily, so that a command that needs no rclpy loads
none).
"""
