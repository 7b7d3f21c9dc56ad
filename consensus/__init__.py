"""SNI transfer functions, the gain bound k* of Theorem 1, switching-graph tools and the
control laws (consensus and artificial potential fields) as pure NumPy functions.

This package knows nothing of scenarios, planners or files: ``sim`` composes it.
"""

__all__: list[str] = []
