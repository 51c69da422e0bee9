"""uvicorn's WebSocket protocol with a cheaper compression level for the frames.

Every viewer's frames are compressed for it alone (permessage-deflate keeps a context
per connection), on the event loop. At zlib's default level 6 a 30 KB update frame takes
about 4 ms, so 24 viewers at 30 frames/s would need three cores for compression alone
and starve every other task of the event loop. Level 1 takes about a fifth of that and
the frames come out some 10 % larger (``python -m backend.bench.service_load``).
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from uvicorn.config import Config
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from uvicorn.server import ServerState
from websockets.extensions.permessage_deflate import ServerPerMessageDeflateFactory
from websockets.server import ServerProtocol

DEFLATE_LEVEL = 1


class FastDeflateProtocol(WebSocketsSansIOProtocol):
    """``ws="websockets-sansio"`` with permessage-deflate at DEFLATE_LEVEL."""

    def __init__(
        self,
        config: Config,
        server_state: ServerState,
        app_state: dict[str, Any],
        _loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        super().__init__(config, server_state, app_state, _loop)
        if config.ws_per_message_deflate:
            deflate = ServerPerMessageDeflateFactory(
                server_max_window_bits=12,
                client_max_window_bits=12,
                compress_settings={"memLevel": 5, "level": DEFLATE_LEVEL},
            )
            self.conn = ServerProtocol(
                extensions=[deflate],
                max_size=config.ws_max_size,
                logger=logging.getLogger("uvicorn.error"),
            )
