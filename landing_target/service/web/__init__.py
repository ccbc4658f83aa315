"""The field page: an opt-in, read-only HTTP server in the daemon (``[service] web_port``).

One page (``static/``, served from the package) and JSON endpoints answer "does it see the pad,
does the autopilot hear it, what do I change" (docs/field-page.md). The pipeline never waits
for it: the processing thread publishes immutable snapshots (:mod:`.status`) and frame
references (:class:`~landing_target.service.debug_stream.FramePublisher`, shared with the debug
stream); the server's own threads only read them.
"""

from landing_target.service.web.server import WebServer

__all__ = ["WebServer"]
