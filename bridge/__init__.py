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
from .matching import MatchedTcp, MatchStats, TcpMatcher
from .makeblock import MakeblockBackend, SerialLink
from .measuring import measure, prompt_tcp_source, sim_tcp_source, stream_tcp_source
from .mirroring import MirrorStats, Sampler, mirror
from .registry import BACKENDS, open_backend, register_backend
from .replay import ReplayBackend
from .sinks import TableSink, open_sinks
from .stream import Observation, RunInfo, Sample, SampleBus
from .safety import SafeArm
from .sim import SimBackend, SimFaults, parse_drift
from .tcp_source import (LineTcpSource, SimTracker, TcpLineError, TcpSample, TcpSource, TcpSourceStats, open_tcp_source,
                         parse_tcp_line)

__all__ = [
    "BACKENDS", "Backend", "BaseBackend", "BridgeFault", "ExecuteReport", "FAULT_KINDS", "FirmwareEmulator",
    "HebiBackend", "JointMapping", "JointState", "LineTcpSource", "LinkGripper", "MakeblockBackend",
    "MatchStats", "MatchedTcp", "MirrorStats", "Observation", "ProtocolError", "ReplayBackend", "RunInfo",
    "SafeArm", "Sample", "SampleBus", "SampleLog", "Sampler", "SerialGripper", "SerialLink", "SimBackend",
    "SimFaults", "SimGripper", "SimTracker", "TableSink", "TcpLineError", "TcpMatcher", "TcpSample",
    "TcpSource", "TcpSourceStats", "check_command", "execute_path", "measure", "mirror", "mstop_triggered",
    "open_backend", "open_gripper", "open_sinks", "open_tcp_source", "parse_drift", "parse_tcp_line",
    "prompt_tcp_source", "register_backend", "sim_tcp_source", "stream_tcp_source",
]
