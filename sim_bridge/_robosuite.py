"""Import robosuite without its import-time warnings (no private macro file, no robosuite_models, no mink
whole-body IK: none applies to this bench). Later robosuite log messages still reach stderr."""

from __future__ import annotations

import contextlib
import io
import logging
import sys
from types import ModuleType


def import_robosuite() -> ModuleType:
    if "robosuite" not in sys.modules:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            import robosuite  # noqa: F401
        # robosuite's console handler captured the redirected stream: give it the real stderr back.
        for handler in logging.getLogger("robosuite_logs").handlers:
            if type(handler) is logging.StreamHandler:
                handler.setStream(sys.stderr)
    return sys.modules["robosuite"]
