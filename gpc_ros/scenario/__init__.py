"""One params set builds every block: params files and their validation, the builders of the
plant, estimator, controller and supervisor for the in-process loop and for every node, the live
plant and its journal, and the diagnostics layouts the nodes publish. ROS-free; may import every
sub-package below it (``core``, ``control``, ``estimation``, ``supervision``, ``sim``) and
``plant_sim``.
"""
