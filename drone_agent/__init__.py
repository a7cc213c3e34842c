"""The drone agent: one drone's onboard software (``python -m drone_agent --id I``, ``swarm agent``)."""
