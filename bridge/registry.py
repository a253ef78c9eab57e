"""The backend registry: drivers behind one interface (:class:`~armtwin.bridge.backend.Backend`),
created by name. A driver module is imported only when its backend is opened, so asking for
``sim`` never imports hebi-py or pyserial.
"""
from __future__ import annotations

import importlib
from typing import Any, Callable

from armtwin.errors import ArmtwinError


def _sim(ps, *, true_ps=None, scene=None, port=None, **options):
    from .sim import SimBackend

    return SimBackend(true_ps if true_ps is not None else ps, scene, **options)


def _hebi(ps, *, true_ps=None, scene=None, port=None, **options):
    from .hebi_backend import HebiBackend

    return HebiBackend(ps, **options)


def _makeblock(ps, *, true_ps=None, scene=None, port=None, **options):
    from .makeblock import MakeblockBackend

    if not port:
        raise ArmtwinError("the makeblock backend needs a serial port; pass --port DEV (e.g. /dev/ttyUSB0)")
    return MakeblockBackend(ps, port, **options)


def _replay(ps, *, true_ps=None, scene=None, port=None, log=None, **options):
    from .replay import ReplayBackend

    return ReplayBackend(ps, log, **options)


#: backend name -> factory ``f(ps, *, true_ps, scene, port, **options) -> Backend`` (not connected)
BACKENDS: dict[str, Callable[..., Any]] = {"sim": _sim, "hebi": _hebi, "makeblock": _makeblock, "replay": _replay}


def register_backend(name: str, factory: Callable[..., Any] | str) -> None:
    """Add a driver: ``factory`` is a callable or a ``"module:callable"`` string (imported on use)."""
    if isinstance(factory, str):
        mod, _, attr = factory.partition(":")

        def load(ps, **kw):
            return getattr(importlib.import_module(mod), attr)(ps, **kw)

        BACKENDS[name] = load
    else:
        BACKENDS[name] = factory


def open_backend(name: str, ps, *, true_ps=None, scene=None, port=None, **options):
    """Create (not connect) the backend ``name`` for the model parameter set ``ps``.

    ``sim``: a :class:`~armtwin.bridge.sim.SimBackend` whose true robot is ``true_ps``
    (default ``ps``) in ``scene``; ``options`` go to ``SimBackend``.
    ``hebi``: :class:`~armtwin.bridge.hebi_backend.HebiBackend` (options ``family``, ``names``,
    ``group``, ...). ``makeblock``: :class:`~armtwin.bridge.makeblock.MakeblockBackend` on
    ``port`` (required). ``replay``: :class:`~armtwin.bridge.replay.ReplayBackend` of the recording
    ``log`` (options ``topic``, ``realtime``, ``speed``).
    """
    factory = BACKENDS.get(name)
    if factory is None:
        raise ArmtwinError(f"unknown backend {name!r}; expected one of {', '.join(BACKENDS)}")
    return factory(ps, true_ps=true_ps, scene=scene, port=port, **options)
