"""The FastAPI app: the composition root that wires runtime, store and sinks together; routers, schemas,
auth and the WebSocket hub. Thin: it validates, authorises and delegates.

May import everything above it.
"""
