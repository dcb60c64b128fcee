"""The browser viewer: ``mlmg serve graph.mlmg`` and ``mlmg view clip.bvh`` (FastAPI + three.js):
the app, one session per tab, one stepping loop for them all, downloads, the loopback Host guard,
and the launch of ``mlmg serve`` and ``mlmg view``, which open a file and serve it."""

from mlmg.apps.server.app import create_app

__all__ = ["create_app"]
