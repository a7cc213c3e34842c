"""The world server: simulator and motion capture of a run (``python -m world_server``, ``swarm world``)."""
