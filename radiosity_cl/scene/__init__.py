"""Scenes: the Mitsuba 3 XML subset (and the equivalent dict) loaded into a :class:`Scene`."""

from .scene import BSDF, Camera, Scene, Shape, Texture  # noqa: F401
