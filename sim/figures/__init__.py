"""Figures, drawn with Matplotlib's object-oriented API (``matplotlib.figure.Figure``, no
pyplot state), so they render headless and in notebooks alike. One module per figure family."""

__all__: list[str] = []
