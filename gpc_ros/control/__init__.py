"""The control laws: the incremental law every controller runs (``control_law``), GPC (``gpc``),
constrained GPC's QP under amplitude, rate and output limits (``constrained_gpc``, its signal
filters in ``signal_filters``), pole
placement (``pole_placement``) and velocity PID (``pid``). ROS-free; may import only
``gpc_ros.core``.
"""
