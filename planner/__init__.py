"""Leader path planning: workspace geometry, OMPL planners with an exact motion validator,
and the exact shortest path among circular obstacles for optimality gaps."""

__all__: list[str] = []
