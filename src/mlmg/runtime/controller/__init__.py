"""The layered run-time controller."""

from mlmg.runtime.controller.controller import Controller, Event, EventLog, RequestResult, Settings

__all__ = ["Controller", "Event", "EventLog", "RequestResult", "Settings"]
