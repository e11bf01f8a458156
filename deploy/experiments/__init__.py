"""Experiments: sweeps over missions, the results table, figures, reports and replays.

The metrics themselves live in ``world.metrics`` (computed from a run's recording); this
package runs many recordings and turns them into tables and pictures.
"""
