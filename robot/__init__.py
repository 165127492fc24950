"""The live robot: the emulated BugBot behind real HTTP/WebSocket/MJPEG servers, sessions, a client.

``robot.serve`` runs the robot paced to the wall clock behind aiohttp servers (port 80's routes,
port 81's camera, a debug port); ``robot.session`` records every host input with its virtual
arrival time and replays it offline bit for bit; ``robot.host_client`` is an asyncio client that
speaks the UIs' protocol. The servers are transport only: routes, status codes and decisions are
the ported firmware's, run in its emulated ``async_tcp`` and ``httpd`` tasks.
"""
