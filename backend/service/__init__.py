"""The FastAPI service: sessions, REST routes, WebSocket streaming, storage."""
