"""Report: figures (Figs. 1-7 style) and the Markdown report, from result files.
The numerics never import this package."""
