"""Co-simulation glue: scenarios, SUMO adapter, zenoh bus, agents, orchestrator, recorder, CLI."""
