"""Learned agents: the adapter between the environment and SB3, configurations, checkpoints,
imitation of the reference, and the shipped agents by name (:func:`load`, :func:`shipped`)."""

from .shipped import load, shipped

__all__ = ["load", "shipped"]
