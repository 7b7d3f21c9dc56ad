"""Leader path planning: workspace geometry, OMPL planners with an exact motion validator
(``ompl_backend``), restarts combined by path hybridization (``restarts``, ``hybridization``,
``shortcut``), the exact shortest path among circular obstacles for optimality gaps
(``optimal``) and as a planner of its own (``exact_path``)."""

__all__: list[str] = []
