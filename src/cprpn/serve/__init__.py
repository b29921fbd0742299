"""``cprpn serve``: the HTTP planning service and its browser viewer (the ``[serve]`` extra).

``create_app()`` builds the FastAPI app (routes in :mod:`cprpn.serve.app`); ``cprpn serve`` runs
it with uvicorn. The viewer's files live in ``cprpn/web``. Names are imported lazily so that
``cprpn --help`` (which reads :mod:`cprpn.serve.limits`) works without the extra installed.
"""
from __future__ import annotations

__all__ = ["Limits", "create_app"]


def __getattr__(name: str):
    if name == "create_app":
        from cprpn.serve.app import create_app
        return create_app
    if name == "Limits":
        from cprpn.serve.limits import Limits
        return Limits
    raise AttributeError(f"module 'cprpn.serve' has no attribute {name!r}")
