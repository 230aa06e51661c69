"""
The physics' public face: the paper's closed forms as ``decel_drag_ros.model``.

The functions and constants live in :mod:`decel_drag_ros.physics.model` (Eqs. 1-16, Tables
1-2, ISA density, the paper's validity checks); this module re-exports them under the names
external code uses (``from decel_drag_ros import model; model.drag_function(...)``). It
belongs to the physics layer and imports only from it; the package's own modules import
:mod:`decel_drag_ros.physics.model` directly.
"""
from .physics.model import *  # noqa: F401,F403  (re-exported)
