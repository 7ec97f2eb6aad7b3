"""gpc_ros: self-tuning Generalized Predictive Control for ROS 2, after McIntosh (1988).

The algorithm modules (``poly``, ``gpc``, ``pole_placement``, ``pid``, ``control_law``,
``analysis``, ``estimation``, ``supervisor``, ``simulator``) import no ROS module; only
``gpc_ros.nodes`` does.
"""

__version__ = '0.1.0'
