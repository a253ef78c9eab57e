"""armtwin.bridge — hardware-in-the-loop: backends (sim, hebi, makeblock), the safety layer,
mirroring, measurement capture and path execution. See ``docs/bridge.md``.

Names are imported lazily so that ``armtwin.bridge.protocol`` and friends do not pull in
PyBullet or hebi-py.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "BridgeFault": "errors", "ProtocolError": "errors", "FAULT_KINDS": "errors",
    "JointState": "backend", "Backend": "backend", "BaseBackend": "backend",
    "JointMapping": "backend", "open_backend": "backend", "check_command": "backend",
    "SimBackend": "sim", "SimFaults": "sim",
    "HebiBackend": "hebi_backend", "mstop_triggered": "hebi_backend",
    "MakeblockBackend": "makeblock", "SerialLink": "makeblock",
    "SerialGripper": "gripper",
    "FirmwareEmulator": "emulator",
    "SafeArm": "safety",
    "mirror": "mirror", "MirrorStats": "mirror", "Sampler": "mirror",
    "SampleLog": "log",
    "measure": "measure", "sim_tcp_source": "measure", "prompt_tcp_source": "measure",
    "stream_tcp_source": "measure",
    "execute_path": "execute", "ExecuteReport": "execute",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'armtwin.bridge' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
