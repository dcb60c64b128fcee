"""The browser viewer: ``mlmg serve graph.mlmg`` and ``mlmg view clip.bvh`` (FastAPI + three.js)."""

from mlmg.apps.server.app import create_app

__all__ = ["create_app"]
