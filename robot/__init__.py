"""The BugBot application: the robot assembly, the command line, runs, summaries, live serving.

``robot.assembly`` builds the emulated robot from ``services``, ``devices`` and ``world`` on the
``emu`` virtual machine; ``robot.cli`` is ``bugbot-emu``; ``robot.robot_run`` and
``robot.run_summary`` are ``run``; ``robot.robot_explore`` explores the whole robot.

``robot.serve`` runs the robot paced to the wall clock behind aiohttp servers (port 80's routes,
port 81's camera, a debug port); ``robot.session`` records every host input with its virtual
arrival time and replays it offline bit for bit; ``robot.host_client`` is an asyncio client that
speaks the UIs' protocol. The servers are transport only: routes, status codes and decisions are
the ported firmware's, run in its emulated ``async_tcp`` and ``httpd`` tasks.
"""
