"""The learning loops as objects free of files and wiring (imitation's ``algorithms/`` split).

- :mod:`~gcl.algorithms.gcl_loop`: Guided Cost Learning, Algorithm 1, with MDGPS's global policy;
- :mod:`~gcl.algorithms.policy_step`: q_0 and the KL-constrained update of each condition's controller;
- :mod:`~gcl.algorithms.behaviour_cloning`: the BC baseline;
- :mod:`~gcl.algorithms.rollouts`: sampling trajectories, on the worker executor of
  :mod:`~gcl.algorithms.executor`;
- :mod:`~gcl.algorithms.robot_policy`: π_θ acting on the live state and camera frame;
- :mod:`~gcl.algorithms.demos` and :mod:`~gcl.algorithms.settings`: D_demo and the ``[train]`` settings.

They import :mod:`gcl.ioc`, :mod:`gcl.policy`, :mod:`gcl.envs`, :mod:`gcl.perception` and the ground
floor, never :mod:`gcl.pipelines`, :mod:`gcl.cli` or :mod:`gcl.files`: :mod:`gcl.pipelines` reads
the inputs, checkpoints through callbacks and writes the run folders.
"""
