"""One run's stream, opened in one call: the sinks of its outputs (by extension), the live
Foxglove server, and a :class:`StreamFeed` that turns the cycles of a motion through the safety
layer (``SafeArm.on_state``) and the TCP measurements of a campaign into samples and observations
on the bus - for ``execute``, ``measure`` and ``pick-place --backend``, which do not run the
mirror loop themselves.
"""
from __future__ import annotations

import numpy as np

from .sinks import open_sinks
from .stream import Observation, RunInfo, SampleBus, clock_epoch


def stream_bus(outputs=(), *, truncate: bool = False, foxglove_port: int | None = None, announce=None) -> SampleBus:
    """A bus with a sink per output path and, with ``foxglove_port``, a live server
    (``announce(url)`` is told where it listens once it does). Not opened yet."""
    sinks = open_sinks(outputs, truncate=truncate)
    if foxglove_port is not None:
        from .foxglove_live import LiveSink

        sinks.append(LiveSink(foxglove_port, announce=announce))
    return SampleBus(sinks)


class StreamFeed:
    """Samples of a motion and observations of a campaign onto ``bus``: ``on_state(state,
    q_cmd)`` mirrors a cycle on ``twin`` (a twin of its own: the safety layer's is not disturbed),
    ``observe(q, tcp, sigma)`` publishes a TCP measurement, ``unix_time()`` is the backend's clock
    on the stream's time base. The bus is opened here with the run's information."""

    def __init__(self, bus: SampleBus, twin, backend, command: str):
        from .mirroring import Sampler

        self.bus = bus
        self.backend = backend
        self.sampler = Sampler(twin, bus=bus)
        self.joint_names = self.sampler.joint_names
        self.observations: list[Observation] = []
        bus.open(RunInfo.from_twin(twin, command))

    def epoch(self) -> float:
        if self.sampler.epoch is None:
            self.sampler.epoch = clock_epoch(self.backend)
        return self.sampler.epoch

    def unix_time(self) -> float:
        return self.epoch() + float(self.backend.clock())

    def on_state(self, state, q_cmd=None) -> None:
        self.epoch()
        self.sampler(state, age=state.age(self.backend.clock()), q_cmd=q_cmd)

    def observe(self, q, tcp, sigma=None, *, index: int = 0, t: float | None = None) -> Observation:
        """Publish a TCP measurement ``tcp`` at joints ``q`` (now, unless ``t``)."""
        return self.add(Observation(t=self.unix_time() if t is None else float(t), joint_names=self.joint_names,
                                    q=np.asarray(q, dtype=float).copy(), tcp=np.asarray(tcp, dtype=float).copy(),
                                    sigma=None if sigma is None else np.asarray(sigma, dtype=float).copy(),
                                    index=int(index)))

    def add(self, obs: Observation) -> Observation:
        """Keep ``obs`` (:attr:`observations`) and publish it."""
        self.observations.append(obs)
        self.bus.publish(obs)
        return obs

    def close(self) -> None:
        self.bus.close()
