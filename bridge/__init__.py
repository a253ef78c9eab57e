"""armtwin.bridge — hardware-in-the-loop: backends (sim, hebi, makeblock) behind one interface,
the safety layer above them, mirroring, measurement capture and path execution, and the sample
stream (a bus, CSV / JSON-lines / MCAP outputs, a live Foxglove server, recordings replayed as a
backend). See ``docs/bridge.md``.

Nothing here imports PyBullet, hebi-py or pyserial at import time: the simulated arm builds its
twin on ``connect()``, the HEBI and serial drivers import their libraries when opened, and so do
the MCAP, Foxglove and ROS bag outputs and readers.
"""
from __future__ import annotations

from .backend import Backend, BaseBackend, JointMapping, JointState, check_command
from .emulator import FirmwareEmulator
from .errors import FAULT_KINDS, BridgeFault, ProtocolError
from .execute import ExecuteReport, execute_path
from .gripper import LinkGripper, SerialGripper, SimGripper, open_gripper
from .hebi_backend import HebiBackend, mstop_triggered
from .log import SampleLog
from .makeblock import MakeblockBackend, SerialLink
from .measuring import measure, prompt_tcp_source, sim_tcp_source, stream_tcp_source
from .mirroring import MirrorStats, Sampler, mirror
from .registry import BACKENDS, open_backend, register_backend
from .replay import ReplayBackend
from .sinks import TableSink, open_sinks
from .stream import Observation, RunInfo, Sample, SampleBus
from .safety import SafeArm
from .sim import SimBackend, SimFaults

__all__ = [
    "BACKENDS", "Backend", "BaseBackend", "BridgeFault", "ExecuteReport", "FAULT_KINDS", "FirmwareEmulator",
    "HebiBackend", "JointMapping", "JointState", "LinkGripper", "MakeblockBackend", "MirrorStats", "Observation",
    "ProtocolError", "ReplayBackend", "RunInfo", "SafeArm", "Sample", "SampleBus", "SampleLog", "Sampler",
    "SerialGripper", "SerialLink", "SimBackend", "SimFaults", "SimGripper", "TableSink",
    "check_command", "execute_path", "measure", "mirror", "mstop_triggered", "open_backend", "open_gripper",
    "open_sinks", "prompt_tcp_source", "register_backend", "sim_tcp_source", "stream_tcp_source",
]
