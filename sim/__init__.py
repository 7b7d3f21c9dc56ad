"""Scenarios, dynamics, integration and the simulated run of leader-follower navigation.

``sim`` composes ``planner`` (the leader's RRT* path) and ``consensus`` (the control laws);
neither of those imports ``sim``.
"""

__all__: list[str] = []
