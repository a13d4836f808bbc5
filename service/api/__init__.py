"""The HTTP API: one router per file, mounted by :func:`service.app.create_app`.

``health`` (``/healthz``, ``/readyz``, ``/metrics``), ``models`` (``/v1/models``), ``detect``
(``/v1/detect``) and ``targets`` (``/v1/targets``: enrol, list, delete target persons); ``deps``
holds the ``Annotated[..., Depends(...)]`` aliases, ``errors`` the one
error shape every 4xx/5xx uses, ``schemas`` the response models, ``frames`` the request decoding
and ``pool`` the bounded detection thread pool.  ``view`` (the live view ``/view/`` and the
offline ``/docs``) is installed by ``create_app`` with its static files.
"""

from __future__ import annotations

from fastapi import APIRouter

from . import detect, health, models, targets

__all__ = ["ROUTERS"]

ROUTERS: tuple[APIRouter, ...] = (health.router, models.router, detect.router, targets.router)
