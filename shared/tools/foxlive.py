"""The team live in Foxglove (`nashteam view --foxglove`).

Every sample under nashteam/<team>/** (publications, liveliness tokens, the state
queryables polled every second) goes through the same shared.tools.scene.Scene that
writes a recording's derived channels, and each derived message is logged, byte for
byte as a recording holds it, to a Foxglove WebSocket server (foxglove-sdk,
`foxglove.sdk.v1` protocol). Channels are advertised as they first appear; the office
scene is sent again every second (and at once after a client subscribes to it), so a
client that connects late still gets the map. Open it in Foxglove with "Open connection",
"Foxglove WebSocket", `ws://HOST:PORT`.
"""

from __future__ import annotations

import threading
import time

from shared.wire import keys
from shared.wire.recording import Derived, Record, Recorder

__all__ = ["serve", "FoxgloveSink"]


class FoxgloveSink:
    """A recorder's sink that logs each record's derived messages to a Foxglove context."""

    def __init__(self, scene, context):
        self.scene = scene
        self._ctx = context
        self._channels: dict[str, object] = {}
        self._lock = threading.Lock()
        self.logged = 0
        self.failed = 0  # derived messages that could not be made or logged

    def write(self, rec: Record) -> None:
        try:
            out = self.scene.take(rec)
        except Exception:  # a bug or an odd sample: count it, keep serving
            self.failed += 1
            return
        for d in out:
            self.log(d)

    def log(self, d: Derived) -> None:
        import foxglove

        with self._lock:
            ch = self._channels.get(d.topic)
            if ch is None:
                ch = self._channels[d.topic] = foxglove.Channel(
                    d.topic, schema=foxglove.Schema(name=d.schema.name,
                                                    encoding=d.schema.encoding,
                                                    data=d.schema.data),
                    message_encoding=d.encoding, context=self._ctx)
        try:
            ch.log(d.data, log_time=d.t_ns)
            self.logged += 1
        except Exception:  # a closed server: counted
            self.failed += 1

    def flush(self) -> None:
        pass

    def topics(self) -> list[str]:
        with self._lock:
            return sorted(self._channels)


def _listener():
    """A foxglove ServerListener (the SDK's defaults for every other callback) that notes
    a client subscribing to /office, so the map is sent again at once."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def __init__(self):
            self.want_office = threading.Event()

        def on_subscribe(self, client, channel) -> None:
            if channel.topic == "/office":
                self.want_office.set()

    return Listener()


def serve(session, team: str, world_name: str | None, *, host: str, port: int,
          duration: float, stop: threading.Event) -> int:
    """Serve the team to Foxglove until `stop` or `duration` seconds; print the port."""
    import foxglove

    from shared.tools.scene import Scene
    from shared.wire.runtime import announce_ready

    ctx = foxglove.Context()
    listener = _listener()
    server = foxglove.start_server(name=f"nashteam {team}", host=host, port=port,
                                   context=ctx, server_listener=listener)
    sink = FoxgloveSink(Scene(team, world_name=world_name or ""), ctx)
    rec = Recorder(session, sink, keys.team_all(team), team, poll_s=1.0)
    announce_ready("view", foxglove=f"ws://{host}:{server.port}", port=server.port)
    t0 = next_office = time.monotonic()
    try:
        while not stop.is_set() and not (duration and time.monotonic() - t0 >= duration):
            rec.step(0.1)
            now = time.monotonic()
            if sink.scene.world is not None and (now >= next_office
                                                 or listener.want_office.is_set()):
                listener.want_office.clear()
                sink.log(sink.scene.office(time.time_ns()))
                next_office = now + 1.0
    finally:
        rec.close()
        server.stop()
    print(f"served {sink.logged} messages on {len(sink.topics())} channels"
          + (f"; {sink.failed} could not be made" if sink.failed else ""), flush=True)
    return 0
