"""The layered run-time controller (``Controller``), split by seam: ``events`` (the run log),
``settings``, ``track`` and ``modes`` (a layer's track and every change of its mode),
``features`` (what is read every frame about a graph, made once), ``requests`` (rules 1 and 2),
``planning``, ``playback`` (one frame of a track), ``sync`` (the way back to the parent),
``blend_cache`` (transition frames), ``compose`` (the pose), ``outcome`` and ``status`` (what
callers are told), over the shared ``state``, whose tracks are views of the character's
``rows``. Steps run through ``batch`` (the rows of many characters) in the numba ``kernels`` on
the flat ``tables`` of a graph whenever they only play on;
``reference`` keeps the Python-and-numpy path every frame; ``basin`` says how early a
transition may start."""

from mlmg.runtime.controller.controller import Controller
from mlmg.runtime.controller.events import Event, EventLog
from mlmg.runtime.controller.outcome import Answer, RequestOutcome
from mlmg.runtime.controller.settings import Settings
from mlmg.runtime.controller.status import LayerStatus
from mlmg.runtime.controller.track import Mode

__all__ = ["Answer", "Controller", "Event", "EventLog", "LayerStatus", "Mode", "RequestOutcome", "Settings"]
