"""Tac-Bench: visuotactile robot learning benchmark on MuJoCo."""

__version__ = "0.1.0"
