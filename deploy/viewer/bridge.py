"""The live viewer inside ``smartswarm run --view``: a zenoh session of its own on the run's
router, a :class:`deploy.viewer.live.LiveFeed` on it and the web server, in the supervisor
process, beside the run (never in the world's or the hosts' loop)."""
from __future__ import annotations

import os
import time
from typing import Any

from deploy.viewer.live import EventsTail, LiveFeed
from deploy.viewer.server import ViewerServer


class LiveBridge:
    """Created before the run; :meth:`attach` once the router is known; :meth:`close` at the end."""

    def __init__(self, config: dict[str, Any], port: int, out_dir: str,
                 zenoh_config: str | None = None) -> None:
        self.config = config
        self.events = os.path.join(out_dir, "events.jsonl")
        self.created = time.time()
        self.port = port
        self.zenoh_config = zenoh_config
        self.tx: Any = None
        self.server: ViewerServer | None = None
        self.feed: LiveFeed | None = None

    def attach(self, router: str) -> str:
        """Connect to ``router`` and start serving; the viewer's URL."""
        from runtime.platform.transport import Transport

        self.tx = Transport.client(router, self.zenoh_config)
        # statuses from the world's events.jsonl (here: the out dir), not from every act
        tail = EventsTail(self.events, newer_than=self.created - 1.0)
        self.feed = LiveFeed(self.tx, self.config["run"], self.config, events=tail)
        self.server = ViewerServer(self.feed, self.port)
        return self.server.start()

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
        if self.feed is not None:
            self.feed.close()
        if self.tx is not None:
            self.tx.close()
