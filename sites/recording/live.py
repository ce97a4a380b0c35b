"""The live view: a run's streams served to the Foxglove app over its WebSocket protocol.

:class:`LiveView` starts foxglove-sdk's WebSocket server on 127.0.0.1 only (port 0: any free
port) and serves the channels of one foxglove context.  A :class:`~rths.sites.recording.recorder.Recorder`
created with ``context=live.context`` records to its MCAP file and serves the same messages live;
:func:`rths.sites.recording.replay.replay` feeds recorded messages through :meth:`LiveView.feed`.

In the Foxglove app: *Open connection* -> *Foxglove WebSocket* -> the printed ``ws://`` URL, and
import the shipped layout (:data:`LAYOUT_PATH`, from :func:`layout`): tracking (``x_d`` and
``x_m``), tracking error, force-displacement hysteresis and the loop's lateness.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

__all__ = ["LiveView", "layout", "LAYOUT_PATH", "SUBPROTOCOLS"]

#: the WebSocket subprotocols the server speaks (a client must offer one of them)
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")

#: the shipped Foxglove layout (sites named ``numerical`` and ``experimental``)
LAYOUT_PATH = Path(str(resources.files("rths.analysis") / "data" / "foxglove_layout.json"))


def layout(numerical: str = "numerical", experimental: str = "experimental") -> dict:
    """The Foxglove layout of an RTHS run, as a dict (``json.dump`` it to import it in the app).

    Plots: tracking (``x_d`` of the numerical site's trial and ``x_m`` of the experimental site's
    daq), the tracking error the controller acted on, force against displacement at the
    experimental site (hysteresis), and the loop lateness of both sites.
    """
    import foxglove.layouts as fl

    def t(site, stream):
        return f"/rths/{site}/{stream}"

    def plot(title, series, ylabel, **kw):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, y_axis_label=ylabel,
                                                              show_legend=True, **kw))

    tracking = plot("Tracking", [fl.PlotSeries(value=f"{t(numerical, 'trial')}.xd[0]", label="x_d (m)"),
                                 fl.PlotSeries(value=f"{t(experimental, 'daq')}.xm[0]", label="x_m (m)")],
                    "displacement (m)")
    error = plot("Tracking error", [fl.PlotSeries(value=f"{t(experimental, 'command')}.error[0]",
                                                  label="x_m - x_d (m)")], "error (m)")
    hysteresis = plot("Force-displacement",
                      [fl.PlotSeries(value=f"{t(experimental, 'daq')}.fm[0]",
                                     x_value_path=f"{t(experimental, 'daq')}.xm[0]", label="f_m vs x_m")],
                      "force (N)", x_axis_val="custom",
                      x_axis_path=fl.PlotXAxisPath(value=f"{t(experimental, 'daq')}.xm[0]"),
                      x_axis_label="displacement (m)")
    timing = plot("Loop lateness", [fl.PlotSeries(value=f"{t(numerical, 'timing')}.lateness", label=numerical),
                                    fl.PlotSeries(value=f"{t(experimental, 'timing')}.lateness",
                                                  label=experimental)], "lateness (s)")

    def split(direction, a, b):
        return fl.SplitContainer(direction=direction, items=[fl.SplitItem(content=a), fl.SplitItem(content=b)])

    content = split("column", split("row", tracking, error), split("row", hysteresis, timing))
    return json.loads(fl.Layout(content=content).to_json())


class LiveView:
    """A Foxglove WebSocket server on 127.0.0.1 serving one foxglove context.

    Parameters
    ----------
    port : int
        TCP port on 127.0.0.1 (0: any free port; read :attr:`port`).
    context : foxglove.Context, optional
        The context to serve (a recorder's); default: a new one, fed with :meth:`feed`.
    name : str
        Server name shown by the app.
    """

    def __init__(self, port: int = 0, context=None, name: str = "rths") -> None:
        import foxglove

        if not (0 <= int(port) <= 65535):
            raise ValueError(f"live view port must be 0..65535 (0: any free port), got {port!r}")
        self.context = context if context is not None else foxglove.Context()
        # host is fixed: the live view never listens beyond this machine
        self.server = foxglove.start_server(name=name, host="127.0.0.1", port=int(port), context=self.context)
        self._channels: dict = {}
        self.layout_path = LAYOUT_PATH

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def declare(self, messages) -> None:
        """Advertise the channel of every topic in ``messages`` now, before they are fed.

        A client that subscribes to a channel advertised while it is connected can be told the
        channel is unknown (foxglove-sdk 0.30); channels that exist before it connects are safe.
        """
        for m in messages:
            if m.topic not in self._channels:
                self._channel(m)

    def _channel(self, message):
        import foxglove

        schema = foxglove.Schema(name=message.schema_name, encoding=message.schema_encoding,
                                 data=message.schema_data) if message.schema_encoding else None
        ch = foxglove.Channel(message.topic, schema=schema, message_encoding=message.message_encoding,
                              context=self.context)
        self._channels[message.topic] = ch
        return ch

    def feed(self, message) -> None:
        """Serve one recorded message (:class:`rths.sites.recording.replay.Message`) on its topic."""
        ch = self._channels.get(message.topic) or self._channel(message)
        ch.base.log(message.data, message.log_time)

    def close(self) -> None:
        """Stop the server (the channels close with it)."""
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        self.server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class WireTap:
    """The live view of a distributed run, from the wire: the coordinator's copy of the trials and
    measurements the sites exchange over zenoh, served on the recorder's topics and schemas
    (``/rths/numerical/trial``, ``/rths/experimental/daq``, ``/rths/experimental/command``), so
    the shipped layout plots a run as it happens.  With several labs every lab's streams are
    served: ``/rths/experimental.<lab>/{trial,daq,command}`` (the trials the numerical site sent
    that lab).  Callbacks (the coordinator blocks, it never spins); the sites' own loops are
    untouched.
    """

    def __init__(self, session, test_id: str, live: LiveView, dt: float, sites=("experimental",)) -> None:
        import foxglove

        from rths.bus.messages import Daq, Decoder, Trial
        from rths.bus.zenoh import key, lab_stream
        from rths.sites.recording.recorder import SCHEMAS, _encode, topic

        self.live, self.dt = live, float(dt)
        self._encode, self._Trial, self._Daq = _encode, Trial, Daq
        self._decode = Decoder("tap")
        self._xd: dict[tuple, tuple] = {}
        self._ch = {}
        self._subs = []
        for site in sites:
            # a one-lab run keeps the recorder's topics; each of several labs gets its own
            trial_at = "numerical" if site == "experimental" else site
            for where, stream in ((trial_at, "trial"), (site, "daq"), (site, "command")):
                schema = foxglove.Schema(name=SCHEMAS[stream]["title"], encoding="jsonschema",
                                         data=json.dumps(SCHEMAS[stream]).encode())
                self._ch[(site, stream)] = foxglove.Channel(topic(where, stream), schema=schema, message_encoding="json",
                                                            context=live.context)
            self._subs += [session.declare_subscriber(key(test_id, "numerical", lab_stream("trial", site)),
                                                      lambda sample, site=site: self._on(site, sample)),
                           session.declare_subscriber(key(test_id, site, "daq"),
                                                      lambda sample, site=site: self._on(site, sample))]
        self.messages = 0

    def _on(self, site: str, sample) -> None:
        msg = self._decode(sample.payload.to_bytes())
        if msg is None:
            return
        t_ns = time_ns()
        if isinstance(msg, self._Trial):
            self._xd[(site, msg.k)] = msg.xd
            data = self._encode(0, (0, msg.k, msg.k * self.dt, list(msg.xd), list(msg.vd), list(msg.ad),
                                    list(msg.aux) if msg.aux else None))
            self._ch[(site, "trial")].base.log(data, t_ns)
        elif isinstance(msg, self._Daq):
            truth = (list(msg.true_x), list(msg.true_f)) if msg.true_x is not None else (None, None)
            self._ch[(site, "daq")].base.log(self._encode(2, (2, msg.k, (msg.k + 1) * self.dt, list(msg.xm),
                                                              list(msg.fm), *truth)), t_ns)
            xd = self._xd.pop((site, msg.k + 1), None)
            err = None if xd is None else [a - b for a, b in zip(msg.xm, xd)]
            self._ch[(site, "command")].base.log(self._encode(1, (1, msg.k, msg.k * self.dt, list(msg.ctrl), err)), t_ns)
            for old in [j for j in self._xd if j[0] == site and j[1] < msg.k - 64]:
                del self._xd[old]
        self.messages += 1

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closed
                pass
        for ch in self._ch.values():
            ch.close()


def time_ns() -> int:
    import time

    return time.time_ns()
