"""The in-process closed loop and what is computed from it: the simulator that calls the blocks
in contract order (``simulator``), closed-loop analysis of a law against a process model
(``analysis``, over the Table 5.1 processes of ``plant_sim``) and per-segment performance
metrics (``metrics``). ROS-free; may import ``core``, ``control``, ``estimation``,
``supervision`` and ``plant_sim`` (the simulated plants, the same layer).
"""
