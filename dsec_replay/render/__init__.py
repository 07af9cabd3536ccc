"""Renderers: they draw what the metrics computed and compute nothing themselves.

``templates/`` holds the jinja2 templates (autoescaping on) and the one stylesheet; ``figures``
draws the per-run matplotlib figures, ``tables`` the batch tables (pandas), ``timeline`` the Rerun
recording, ``export`` the PlotJuggler/Foxglove-friendly run-table export.
"""
