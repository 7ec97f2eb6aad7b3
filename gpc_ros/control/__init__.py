"""The control laws: the incremental law every controller runs (``control_law``), GPC (``gpc``),
pole placement (``pole_placement``) and velocity PID (``pid``). ROS-free; may import only
``gpc_ros.core``.
"""
