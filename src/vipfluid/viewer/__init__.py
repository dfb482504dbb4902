"""The interactive viewer (``vipfluid view``, docs/viewer.md): the live simulation in a
``ti.GUI`` window through the SSF renderer, the mouse as the gaze point.

Importing this package imports no Taichi: :class:`Controller` (the key / mouse state machine)
and :func:`parse_script` are pure Python; :class:`Viewer` and :class:`ViewerOptions` load
:mod:`vipfluid.viewer.app` (which imports Taichi) on first access.
"""
from __future__ import annotations

from .controller import (HELP, KEYMAP, VIEWS, Controller, ScriptEvent, action_for, parse_key, parse_script,
                         window_to_eye_uv)

__all__ = ["HELP", "KEYMAP", "VIEWS", "Controller", "ScriptEvent", "Viewer", "ViewerOptions", "action_for",
           "parse_key", "parse_script", "window_to_eye_uv"]


def __getattr__(name):
    if name in ("Viewer", "ViewerOptions"):
        from . import app
        return getattr(app, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
